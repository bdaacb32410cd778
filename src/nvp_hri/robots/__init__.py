"""Stage 7, execution: one robot interface (base) and its backends."""
