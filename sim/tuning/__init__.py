"""Robust tuning of a spec's tunables over Monte Carlo uncertainty (`kappa tune`)."""
