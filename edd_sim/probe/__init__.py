"""Probing: shifts, counterfactual pairs, the probe run, its sets, metrics and report."""
