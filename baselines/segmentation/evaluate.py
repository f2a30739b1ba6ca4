"""Scoring chapter 5's outputs directly with :mod:`nyud.metrics.cub` (Table 5.2, Figures 5.3-5.4).

Per tree: weighted and unweighted CUB (complete cut, thesis eq. 5.11/5.15) and the number of
regions (nodes). Per merging stage (Figure 5.4) the bound is the ``tree`` scorer's
:func:`nyud.metrics.tasks.tree.oracle_grouping_coverage` of the stage's partition.
Boundary maps: tolerance-matched precision/recall/F (:func:`nyud.baselines.features.boundaries.boundary_prf`).
Leaves: their CUB and the share of leaves spanning two ground-truth instances.

Until the ``tree`` task is scored by ``nyud score`` these functions read tree submissions
(:func:`read_tree_submission`) and write the same metric keys the leaderboard reads
(``weighted_cub``, ``unweighted_cub``, ``num_regions``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from nyud.baselines.hierarchy.trees import read_tree_files
from nyud.errors import InputFormatError
from nyud.metrics.cub import SegmentationTree, coverage_upper_bound


def score_tree(tree: SegmentationTree, target: np.ndarray) -> dict:
    """CUB (weighted/unweighted) and regions of one tree."""
    result = coverage_upper_bound(tree, target)
    return {"weighted_cub": result.weighted, "unweighted_cub": result.unweighted,
            "num_regions": tree.num_nodes, "cub_seconds": result.seconds}


def leaf_quality(leaves: np.ndarray, target: np.ndarray) -> dict:
    """How good the leaves are as building blocks.

    ``leaf_cub``: weighted coverage of the leaves grouped by their majority ground-truth region
    (each leaf joins the labelled region covering most of it; mostly unlabelled leaves stay
    alone; :func:`nyud.metrics.tasks.tree.oracle_grouping_coverage`, the Figure 5.4 bound): only
    leaves that straddle regions keep it below 1. ``spanning_two``: the share of leaves in which at least two labelled ground-truth
    regions each cover more than 5% of the leaf's labelled pixels.
    """
    from nyud.metrics.tasks.tree import oracle_grouping_coverage

    leaves = np.asarray(leaves, np.int64)
    n = int(leaves.max()) + 1
    ids, t = np.unique(np.asarray(target).ravel(), return_inverse=True)
    hist = np.bincount(leaves.ravel() * ids.size + t, minlength=n * ids.size).reshape(n, ids.size)
    lab = hist[:, ids != 0]
    size = np.maximum(lab.sum(axis=1), 1)
    spanning = ((lab > 0.05 * size[:, None]).sum(axis=1) >= 2) & (lab.sum(axis=1) > 0)
    return {"leaf_cub": oracle_grouping_coverage(leaves, target), "leaves": n, "spanning_two": float(spanning.mean())}


def mean_std(values) -> tuple[float, float]:
    v = np.asarray(list(values), float)
    if not v.size:
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def read_tree_submission(folder: str | Path) -> tuple[dict, dict[str, tuple[SegmentationTree, np.ndarray]]]:
    """Manifest and per-frame ``(tree, stage)`` of a tree submission folder."""
    import cv2

    folder = Path(folder)
    try:
        manifest = json.loads((folder / "manifest.json").read_text())
    except (OSError, ValueError) as exc:
        raise InputFormatError(f"unreadable manifest ({exc})", path=folder / "manifest.json") from None
    trees = {}
    for npz in sorted(folder.glob("*/*.tree.npz")):
        fid = f"{npz.parent.name}/{npz.name[:-len('.tree.npz')]}"
        png = npz.with_name(npz.name[:-len(".tree.npz")] + ".png")
        image = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise InputFormatError("tree leaf image missing or unreadable", path=png, field="png")
        with np.load(npz, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        trees[fid] = read_tree_files(image, arrays, where=str(npz))
    return manifest, trees
