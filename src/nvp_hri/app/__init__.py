"""Stage 7 glue: the demo session, the benchmark and the scenario files."""
