"""Guaranteed estimation: prediction, one-frame solver, the streaming estimator."""
