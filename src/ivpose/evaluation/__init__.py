"""Scoring against ground truth, the paper experiments, figures, reports, codac oracle."""
