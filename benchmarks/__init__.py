"""Benchmarks: scripts that print medians (run them with `python -m benchmarks.<name>`)."""
