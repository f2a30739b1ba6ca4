"""Energies and solvers shared by the chapters (alpha-expansion, ILP, MPLP); arrays only.

- :class:`~nyud.baselines.inference.potts.PottsEnergy`: unary + per-edge Potts weights, on any
  graph (:meth:`~nyud.baselines.inference.potts.PottsEnergy.on_grid` for 4/8-connected grids);
- :func:`~nyud.baselines.inference.expansion.alpha_expansion` ``(energy, *, init=None,
  max_cycles=20, order=None) -> SolveResult``;
- :class:`~nyud.baselines.inference.mplp.JointExemplarEnergy` (thesis eq. 6.9) and
  :func:`~nyud.baselines.inference.mplp.solve_mplp` ``(problem, MPLPConfig()) -> SolveResult``:
  MPLP on the dual 6.16 with the exact Appendix A subproblems;
- :class:`~nyud.baselines.inference.cardinality_cut.CardinalityCutProblem` and
  :func:`~nyud.baselines.inference.cardinality_cut.solve_cardinality_cut`: tree cuts with
  class-cardinality potentials (thesis §6.1.1), exact by CP-SAT;
- :class:`~nyud.baselines.inference.result.SolveResult`: the one result type of every solver.
"""
