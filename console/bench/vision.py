"""Benchmark rows for vision."""
