"""Reading and writing datasets and result folders (no computation, no scoring)."""
