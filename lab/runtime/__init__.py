"""Processes of a run: the daemon runtime, `lab up`, and the remote viewers."""
