"""Benchmarks: scripts that print measured figures (run each as a script)."""
