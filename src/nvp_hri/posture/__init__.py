"""Stage 3, deictic posture: skeletons, the pointing ray, and the pointed target."""
