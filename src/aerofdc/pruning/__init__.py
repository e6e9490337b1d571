"""Structured pruning with Torch-Pruning: the criteria and the pruning call."""
