"""Stage 1, running: experiment files (spec), the matrix runner, the results store and provenance."""
