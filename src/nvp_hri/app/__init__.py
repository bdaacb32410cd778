"""The interaction loops on top of the stages: the demo session (simulated cell), the live loop
(``nvp-hri run``), what they share (events, the held object), the benchmark and the scenarios."""
