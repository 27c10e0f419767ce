"""Test tooling: driving the real app window on a virtual X display."""
