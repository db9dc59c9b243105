"""Experiment protocol and metrics."""
