"""Baseline dispatch methods: greedy insertion, a fixed-horizon MILP, and a nearest-vehicle reference."""
