"""Benchmark scripts that print figures (run by `make bench`)."""
