"""Closed-loop simulation: the backends, a run, its result and the results files."""
