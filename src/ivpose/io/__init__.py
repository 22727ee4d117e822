"""Reading and writing files: datasets, results, frames folders, output checks.

No computation and no scoring happen here.
"""
