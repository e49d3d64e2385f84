"""Benchmark rows for teleop."""
