"""Looking at a run without changing it: fragments, energies, shape metrics, and writing the
summary, state and trajectory files."""
