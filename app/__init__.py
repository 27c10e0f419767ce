"""Shatterbox front ends: the command line (commands/), rendering and recording (render/), and the
interactive sandbox app (sandbox/). The engine (sim/) never imports this package."""
