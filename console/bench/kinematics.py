"""Benchmark rows for kinematics (filled by the kinematics package)."""
