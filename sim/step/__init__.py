"""Stepping in Taichi: the State fields, the Control a user changes while it runs, the Solver's
kernels (forces, integration, breaking), settling and fine debris."""
