"""Extent baselines (thesis chapter 8): predict the full extent of support surfaces."""
