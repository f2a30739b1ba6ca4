"""The joint model (thesis §6.2, eq. 6.9) assembled from the piecewise-trained stages (§6.4).

§6.4 trains the joint model piecewise: the exemplar potentials (6.10) and class-cardinality
potentials (6.14) take the subselection model's weights
(:class:`~nyud.baselines.instance.subselection.SubselectionModel`), the pixel potentials (6.11)
and the Potts term (6.15) the assignment model's
(:class:`~nyud.baselines.instance.assignment.AssignmentModel`), each scaled by a factor
(:class:`JointScales`; the thesis picks them on a validation part of the training split — not
done here: the factors are parameters). Pruning (§6.3) enters as masks: a pruned exemplar
class (``E_m = k``) gets no exemplar state and no pixel label, a pruned pixel-to-exemplar pair
no pixel label. The void pixel label (``P_i = 0``) scores 0 (eq. 6.11).

:func:`joint_problem` builds the :class:`~nyud.baselines.inference.mplp.JointExemplarEnergy`;
:func:`instance_map` turns a solution into the ``instance`` task's region map and classes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.baselines.inference.mplp import JointExemplarEnergy
from nyud.baselines.instance.assignment import AssignmentInput, AssignmentModel
from nyud.baselines.instance.subselection import SubselectionInput, SubselectionModel

NEG = -np.inf


@dataclass(frozen=True)
class JointScales:
    """Piecewise-learning scale factors (§6.4) of the exemplar, pixel and pairwise terms."""

    exemplar: float = 1.0
    pixel: float = 1.0
    pairwise: float = 1.0


def joint_problem(exemplars: SubselectionInput, sub_model: SubselectionModel, w_sub: np.ndarray,
                  pixels: AssignmentInput, asg_model: AssignmentModel, w_asg: np.ndarray, *,
                  exemplar_keep: np.ndarray | None = None, pixel_keep: np.ndarray | None = None,
                  scales: JointScales = JointScales(),
                  pixel_exemplars: np.ndarray | None = None) -> JointExemplarEnergy:
    """The eq. 6.9 energy of one image (module docstring).

    ``pixels.features`` ``(N, S, D)`` holds the exemplars ``pixel_exemplars`` ``(S,)`` (None:
    all ``M`` tree nodes, ``S = M``); the others get no pixel label, so eq. 6.13 keeps them
    unselected. ``pixels.exemplar_classes`` is ignored (the joint model chooses the classes).
    ``exemplar_keep`` ``(M, K)`` and ``pixel_keep`` ``(N, S)`` or ``(N, S, K)`` (class-specific,
    :class:`~nyud.baselines.instance.pruning.PixelPruner`) are the pruning masks (None = keep all).
    """
    wex, wcard = sub_model.split(w_sub)
    wun, _ = asg_model.split(w_asg)
    f_ex = np.asarray(exemplars.features, dtype=np.float64)
    m, k = f_ex.shape[0], sub_model.num_classes
    feats = np.asarray(pixels.features, dtype=np.float64)
    n = feats.shape[0]
    cover = np.arange(m) if pixel_exemplars is None else np.asarray(pixel_exemplars, dtype=np.int64)
    if feats.shape[1] != cover.size:
        raise ValueError(f"pixel features must cover the {cover.size} exemplars, got {feats.shape[1]}")
    column = np.full(m, -1, dtype=np.int64)                 # exemplar -> its column of feats
    column[cover] = np.arange(cover.size)
    keep_e = np.ones((m, k), bool) if exemplar_keep is None else np.asarray(exemplar_keep, bool)
    keep_p = np.ones((n, cover.size), bool) if pixel_keep is None else np.asarray(pixel_keep, bool)
    ex_score = np.zeros((m, k + 1))
    ex_score[:, 1:] = np.where(keep_e, scales.exemplar * (f_ex @ wex.T), NEG)
    lab_m, lab_c = np.nonzero(keep_e & (column >= 0)[:, None])   # one pixel label per kept (m, c)
    label_exemplar = np.concatenate([[-1], lab_m])
    label_class = np.concatenate([[0], lab_c + 1])
    # W^{un}_c · f_{i,m} for every kept (m, c)
    col = column[lab_m]
    score = np.einsum("nld,ld->nl", feats[:, col, :], wun[lab_c])
    keep_l = keep_p[:, col] if keep_p.ndim == 2 else keep_p[:, col, lab_c]
    # labels no pixel keeps are dropped (they change neither the optimum nor the bound)
    used = keep_l.any(axis=0)
    label_exemplar = np.concatenate([[-1], lab_m[used]])
    label_class = np.concatenate([[0], lab_c[used] + 1])
    score, keep_l = score[:, used], keep_l[:, used]
    score = np.where(keep_l, scales.pixel * score, NEG)
    pixel_score = np.concatenate([np.zeros((n, 1)), score], axis=1)
    pair = -scales.pairwise * asg_model.potts(pixels, w_asg)
    return JointExemplarEnergy(parent=exemplars.parent, exemplar_score=ex_score, pixel_score=pixel_score,
                               label_exemplar=label_exemplar, label_class=label_class,
                               edges=np.asarray(pixels.edges).reshape(-1, 2), pair_score=pair,
                               cardinality_score=scales.exemplar * wcard)


def instance_map(superpixels: np.ndarray, problem: JointExemplarEnergy,
                 pixel_labels: np.ndarray) -> tuple[np.ndarray, dict[int, int]]:
    """``(regions (H, W) uint16, {region id: class})``: one region per used exemplar, 0 = void."""
    lab = np.asarray(pixel_labels, dtype=np.int64)
    ex = problem.label_exemplar[lab]
    used = np.unique(ex[ex >= 0])
    region_of = np.zeros(problem.num_exemplars + 1, dtype=np.int64)  # index ex + 1
    region_of[used + 1] = np.arange(1, used.size + 1)
    per_sp = region_of[ex + 1]
    classes = {}
    for r, e in enumerate(used, start=1):
        classes[r] = int(problem.label_class[lab[ex == e][0]])
    return per_sp[np.asarray(superpixels)].astype(np.uint16), classes
