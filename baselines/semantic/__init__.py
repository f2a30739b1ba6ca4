"""Semantic segmentation with 3D location priors (thesis chapter 4).

Modules: :mod:`.descriptors` (the five descriptor kinds of section 4.4.1), :mod:`.superpixels`
(S_RGB, S_RGBD), :mod:`.priors` (2D and 3D location priors, section 4.2/4.4.2), :mod:`.potentials`
(the transition potentials eq. 4.5), :mod:`.appearance` (the one-hidden-layer network),
:mod:`.model` (features -> energy eq. 4.1 -> labels), :mod:`.methods` (the registered baselines of
Tables 4.1-4.3). docs/semantic.md states every choice the thesis leaves open.
"""
