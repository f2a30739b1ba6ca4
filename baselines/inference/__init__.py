"""Energies and solvers shared by the chapters (alpha-expansion, ILP, MPLP); arrays only."""
