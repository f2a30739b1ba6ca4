"""Chapter 6: exemplar-based instance segmentation (thesis ch. 6, Appendix A).

- :mod:`~nyud.baselines.instance.exemplars`: exemplars of a segmentation tree, their overlap and
  purity with the ground truth, the subselection targets (§6.1.1) and the pixel-assignment
  training selection (eq. 6.8);
- :mod:`~nyud.baselines.instance.subselection`: stage 1, the subselection structured model
  (tree cut with class-cardinality potentials, incomplete tree constraint, Hamming loss) for
  BCFW; its exact solver is :mod:`nyud.baselines.inference.cardinality_cut` (CP-SAT);
- :mod:`~nyud.baselines.instance.assignment`: stage 2, the superpixel/pixel assignment CRF
  (Table 6.1/6.2 feature subsets, class-specific unary weights, learned Potts term,
  alpha-expansion) as a BCFW structured model;
- :mod:`~nyud.baselines.instance.pruning`: exemplar-label pruning (§6.3.1) and its report;
- :mod:`~nyud.baselines.instance.joint`: the joint model (eq. 6.9) assembled from the two
  stages' weights and the pruning masks (§6.4), and its instance map;
- :mod:`~nyud.baselines.instance.methods`: the registered methods (``instance-exemplar-subselection``);
- the joint model's energy and MPLP solver live in the shared room,
  :mod:`nyud.baselines.inference.mplp`.

This chapter never imports chapter 5 (``baselines/segmentation/``); it uses the shared rooms.
"""
