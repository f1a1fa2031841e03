"""Analyses built on the core: design rules, bifurcation, tolerance, calibration."""
