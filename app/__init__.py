"""Shatterbox front ends: command line (and later viewers, recorder, sandbox app)."""
