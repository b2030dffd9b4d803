"""Evaluation: the paper's single-artifact and sequence tables, the native MuJoCo C replay, and
the value check.

Imports every earlier stage (artifacts, sim, policies, training)."""
