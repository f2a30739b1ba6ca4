"""Thesis chapter 5: segmentation-tree methods (greedy and global tree inference)."""
