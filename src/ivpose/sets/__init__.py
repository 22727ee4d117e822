"""Set computations: contractors, q-relaxed contractors, pavers and subpavings."""
