"""Descriptors shared by several chapters: dense SIFT and its sparse-coding codebook, histograms."""
