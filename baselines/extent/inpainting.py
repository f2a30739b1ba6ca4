"""Binary in-painting of ternary images: the thesis's Figure 8.4 baselines and the CCRF.

Every method maps a ternary image ``y`` (``1`` inside, ``0`` outside, ``-1`` unknown) to a
binary completion that keeps every observed pixel:

- ``graph-cut-4`` / ``graph-cut-8``: the pairwise Ising MRF of eq. 8.5 on the 4- / 8-connected
  grid, minimised exactly by one graph cut (:func:`nyud.baselines.inference.ccrf.solve_ising`);
  its parameter is the fill bias (the cost of leaving an unknown pixel empty, relative to a cut
  edge of weight 1).
- ``patch``: exemplar-based in-painting in the manner of Criminisi, Perez and Toyama (2004) —
  our implementation on binary images, not the (unnamed) "non-parametric patch-matching
  algorithm" the thesis compares with. Repeatedly take the unknown-border pixel whose patch
  holds the most known pixels (the confidence term; binary images have no isophotes, so there
  is no data term), find the fully known source patch with the smallest sum of squared
  differences over the target's known pixels, and copy its values into the target's unknown
  pixels. Its parameter is the patch size.
- ``ccrf``: the CCRF with edge groups detected in ``y`` (:mod:`nyud.baselines.extent.edge_groups`),
  parameters ``lambda`` (slope), ``theta`` (cap) and the Ising weight of edges in no group.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import ndimage

from nyud.baselines.extent.edge_groups import EdgeGroupConfig, build_edge_groups
from nyud.baselines.inference.ccrf import EPSILON, CCRFProblem, solve_ccrf, solve_ising


@dataclass(frozen=True)
class CCRFInpaintConfig:
    slope: float = 1.0      # lambda
    cap: float = 6.0        # theta
    ising: float = 1.0      # kappa: cost of a cut edge in no group
    bias: float = EPSILON   # cost of leaving an unknown pixel empty
    max_configurations: int = 256
    parabolas: bool = True
    hallucinate: bool = True


def inpaint_graph_cut(observed: np.ndarray, *, connectivity: int = 4, bias: float = EPSILON) -> np.ndarray:
    return solve_ising(observed, weight=1.0, connectivity=connectivity, bias=bias)


def inpaint_ccrf(observed: np.ndarray, config: CCRFInpaintConfig | None = None,
                 groups_config: EdgeGroupConfig | None = None):
    """CCRF completion: the :class:`~nyud.baselines.inference.result.SolveResult` of the solve."""
    config = config or CCRFInpaintConfig()
    groups_config = groups_config or EdgeGroupConfig()
    groups = build_edge_groups(observed, groups_config, parabolas=config.parabolas,
                               hallucinate=config.hallucinate)
    problem = CCRFProblem(observed, groups.groups, groups.hierarchies, slope=config.slope,
                          cap=config.cap, ising=config.ising, bias=config.bias)
    return solve_ccrf(problem, max_configurations=config.max_configurations)


def inpaint_patch(observed: np.ndarray, *, patch: int = 9, max_sources: int = 20000,
                  rng: np.random.Generator | None = None) -> np.ndarray:
    """Exemplar-based binary in-painting (module docstring); deterministic for a given ``rng``.

    Source patches are the fully observed ``patch x patch`` windows (a random subset of
    ``max_sources`` when there are more). Unknown pixels no known patch reaches stay empty.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    y = np.asarray(observed).astype(np.int8)
    half = patch // 2
    padded = np.pad(y, half, mode="constant", constant_values=-1)
    known = padded >= 0
    windows = sliding_window_view(padded, (patch, patch))
    known_windows = sliding_window_view(known, (patch, patch))
    full = known_windows.all(axis=(2, 3))
    sources = windows[full].reshape(-1, patch * patch).astype(np.float64)
    if len(sources) == 0:
        return y == 1
    if len(sources) > max_sources:
        sources = sources[rng.choice(len(sources), max_sources, replace=False)]
    values = padded.astype(np.float64)
    filled = known.copy()
    h, w = y.shape
    while True:
        unknown = ~filled[half:half + h, half:half + w]
        if not unknown.any():
            break
        # front: unknown pixels with a known 4-neighbour
        f = filled[half:half + h, half:half + w]
        front = unknown & ndimage.binary_dilation(f)
        if not front.any():
            break
        rr, cc = np.nonzero(front)
        counts = sliding_window_view(filled, (patch, patch))[rr, cc].sum(axis=(1, 2))
        best = int(np.argmax(counts))
        r, c = int(rr[best]), int(cc[best])
        target = values[r:r + patch, c:c + patch].reshape(-1)
        mask = filled[r:r + patch, c:c + patch].reshape(-1).astype(np.float64)
        # SSD over the known pixels: sum m (s - t)^2 = m.s^2 - 2 m.(s t) + m.t^2
        # (sources are 0/1, so s^2 = s)
        ssd = sources @ mask - 2.0 * sources @ (mask * target) + float(mask @ target ** 2)
        source = sources[int(np.argmin(ssd))]
        hole = mask == 0
        block = values[r:r + patch, c:c + patch].reshape(-1)
        block[hole] = source[hole]
        values[r:r + patch, c:c + patch] = block.reshape(patch, patch)
        filled[r:r + patch, c:c + patch] = True
    return values[half:half + h, half:half + w] >= 0.5
