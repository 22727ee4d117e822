"""Benchmarks printed by `ivpose bench` (ours vs codac, before vs after)."""
