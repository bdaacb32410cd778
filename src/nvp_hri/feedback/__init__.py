"""Feedback to the operator: the annotated camera image (draw), the operator view in the browser
(web), spoken confirmations (tts) and the 3D log (rerun_log), each an event observer of the loop."""
