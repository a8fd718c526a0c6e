"""A run and its outputs: stepping and output rows, the run directory, VTK, figures."""
