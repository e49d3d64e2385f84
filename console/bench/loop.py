"""Benchmark rows for loop."""
