"""Energy minimisation for support and structure (thesis equations 7.3-7.16).

The energy (7.3)-(7.8) of support ``S``, types ``T`` and structure classes ``M`` is written as
the integer program (7.9)-(7.15) over indicators

- ``s[i, k]``, ``k`` in ``[below by 1..R, h | behind by 1..R, h | ground]`` (``2R' + 1`` options,
  ``R' = R + 1``; section 7.2.2's ordering),
- ``m[i, u]``, ``u`` in the four structure classes,
- ``w[i, k, u, v]`` = ``s[i, k] m[i, u] m[j(k), v]`` (for the hidden supporter ``v`` is ground, for
  the ground option there is no supporter and only ``u`` is indexed),

with coefficients (weights of :class:`EnergyWeights`, the ECCV'12 code's names)

- ``theta_s[i, k] = alpha (-log D_s(k | i)) + psi_SC(i, k)``, ``psi_SC`` of (7.6):
  ``tau (H_i^b - H_j^t)^2`` from below, ``upsilon (V(i, j)^2 + [i's extent not inside j's])``
  from behind (hidden floor: ``tau (H_i^b)^2`` from below, 0 from behind); "below by hidden"
  costs ``alpha rho2 / R`` instead of ``alpha (-log D_s)``;
- ``theta_m[i, u] = beta (-log D_m(u | i))``, plus ``kappa`` for ``u = ground`` when ``H_i^b``
  is above the lowest region's bottom by a margin (global ground consistency, 7.8);
- ``theta_w[i, k, u, v] = lambda psi_TC(u, v, T(k))`` (7.5).

A region without depth has unknown heights and distances: its geometric costs are the frame's
mean known cost of the same term (:func:`_neutral`), never zero.

Constraints: one support and one class per region (7.10), ground consistency
``s[i, ground] = m[i, ground]`` (7.12, the hard term 7.7), marginalisation
``sum_{u,v} w[i, k, u, v] = s[i, k]`` (7.13), consistency with the supported region's class
``sum_{k,v} w[i, k, u, v] <= m[i, u]`` (7.14), and, the symmetric constraint the printed IP
leaves out but the meaning of ``w`` requires, consistency with the supporter's class
``sum_{t,u} w[i, (j, t), u, v] <= m[j, v]`` (7.14'). (7.11 follows from 7.10 and 7.13.) A region
never supports itself (``s[i, i] = 0``). Printed typos read through: (7.13)'s "for all u, v"
means for all i, j, and "1 < j <= R'" in section 7.2.2 means 1 <= j. With
``hidden_floor_exclusive`` (the reference's ``mex_setup_lp.cpp``), ``s[i, h] + m[k, ground] <= 1``
for every i, k and both types, and ``sum_i s[i, below h] + m[i, ground] >= 1``.

The integrality constraints (7.15) are relaxed to ``[0, 1]`` (7.16) and the LP is solved with
OR-Tools GLOP (dual simplex), built directly from a sparse matrix. Rounding (section 7.2.2): each region takes
its most likely structure class; a ground region takes ``S = g``; any other its most likely
non-ground support option; a rounded labelling that breaks the hidden-floor constraints is
repaired by the cheapest support moves (:func:`repair_hidden_floor`). The relaxation is *tight*
when the LP optimum is already integral.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from nyud.baselines.support import GROUND, STRUCTURE_CLASSES
from nyud.errors import DependencyError, NyudError

_EPS = 1e-9


@dataclass(frozen=True)
class EnergyWeights:
    """Coefficients of the energy (7.3)-(7.8), defaulting to the ECCV'12 code's values.

    The thesis prints the energy without weights; Silberman et al.'s released code
    (``Params.m``, ``params.support.coeffsGt``; public copy nazikus/nyu-seg, used in
    ``support/mex_setup_lp.cpp`` and ``support/infer_supports_lp.m``) weights its terms:

    ======================  =====  ==================================================================
    field (reference name)  value  term
    ======================  =====  ==================================================================
    support_data (alpha)    2      ``-log D_s`` of (7.3), every support option
    structure_data (beta)   9      ``-log D_m`` of (7.3)
    global_ground (kappa)   5      ``psi_GGC`` (7.8): added to ``M_i = ground`` when ``H_i^b`` is more
                                   than ``ground_margin`` (0.03 m) above the lowest region's
    transition (lambda)     2      ``psi_TC`` (7.5)
    vertical (tau)          1      ``psi_SC`` (7.6) from below: ``(H_i^b - H_j^t)^2``
    horizontal (upsilon)    2      ``psi_SC`` (7.6) from behind: ``V(i, j)^2``, plus
                                   ``behind_extent_penalty`` (1) when ``i`` reaches below ``j``'s
                                   bottom or above its top
    hidden_below (rho2)     65     replaces ``-log D_s`` of "supported from below by the hidden
                                   region" by ``rho2 / R`` (500 for segmented regions)
    ======================  =====  ==================================================================

    ``global_ground_per_region=True`` uses the thesis's printed (7.8) instead, ``kappa`` once per
    region ``j`` lower than ``i`` by ``ground_margin``. ``hidden_floor_exclusive`` adds the
    reference's constraints that no region is supported by the hidden floor when a visible
    region is ground, and that some region is ground or hidden-supported.
    """

    support_data: float = 2.0
    structure_data: float = 9.0
    global_ground: float = 5.0
    transition: float = 2.0
    vertical: float = 1.0
    horizontal: float = 2.0
    hidden_below: float | None = 65.0
    ground_margin: float = 0.03
    behind_extent_penalty: float = 1.0
    global_ground_per_region: bool = False
    hidden_floor_exclusive: bool = True


#: ``params.support.coeffsSeg``: the same weights, but ``rho2 = 500`` for segmented regions
SEGMENTATION_HIDDEN_BELOW = 500.0


@dataclass
class SupportProblem:
    """Inputs of the energy for one frame (``R`` regions).

    ``support_prob`` is ``(R, 2R + 3)`` over the options ``[below 1..R, h | behind 1..R, h |
    ground]``; ``structure_prob`` ``(R, 4)``; ``bottom``/``top`` heights (NaN = no depth);
    ``horizontal_gap`` ``(R, R)``; ``transition`` ``(2, 4, 4)`` costs of (7.5).
    """

    support_prob: np.ndarray
    structure_prob: np.ndarray
    bottom: np.ndarray
    top: np.ndarray
    horizontal_gap: np.ndarray
    transition: np.ndarray

    @property
    def n_regions(self) -> int:
        return int(self.structure_prob.shape[0])


@dataclass
class Labelling:
    """An assignment: ``option[i]`` indexes the ``2R + 3`` support options, ``structure[i]`` 1..4."""

    option: np.ndarray
    structure: np.ndarray

    def support_rows(self) -> list[tuple[int, int]]:
        """Per region, ``(supporter, type)`` in the submission convention (1-based region ids,
        ``-1`` hidden, ``(0, 0)`` ground)."""
        n = len(self.structure)
        return [decode_option(int(k), n) for k in self.option]


def decode_option(k: int, n: int) -> tuple[int, int]:
    """Option index -> ``(supporter id | -1 hidden | 0 ground, type 1 | 2 | 0)``."""
    if k == 2 * (n + 1):
        return (0, 0)
    t, j = divmod(k, n + 1)
    return (-1 if j == n else j + 1, t + 1)


def encode_option(supporter: int, kind: int, n: int) -> int:
    """Inverse of :func:`decode_option`."""
    if (supporter, kind) == (0, 0):
        return 2 * (n + 1)
    j = n if supporter == -1 else supporter - 1
    return (kind - 1) * (n + 1) + j


@dataclass
class Coefficients:
    theta_s: np.ndarray      # (R, K)
    theta_m: np.ndarray      # (R, 4)
    theta_w_vis: np.ndarray  # (2, 4, 4) per (t, u, v), shared by every visible pair
    theta_w_hid: np.ndarray  # (2, 4) per (t, u)
    hidden_floor_exclusive: bool = False


def _neutral(cost: np.ndarray, known: np.ndarray) -> np.ndarray:
    """``cost`` with its unknown entries (a region without depth) set to the mean known cost.

    A region without depth has no heights or distances: its geometric costs are unknown, not
    zero. Zero would make it the cheapest supporter of every region; the mean of the frame's
    known costs of the same term scores it as an average candidate instead.
    """
    out = np.array(cost, dtype=np.float64)
    ok = known & np.isfinite(out)
    fill = float(out[ok].mean()) if ok.any() else 0.0
    out[~ok] = fill
    return out


def coefficients(problem: SupportProblem, weights: EnergyWeights) -> Coefficients:
    """The objective coefficients of (7.9) (see the module docstring and :class:`EnergyWeights`)."""
    n = problem.n_regions
    bottom, top = problem.bottom, problem.top
    depth = np.isfinite(bottom) & np.isfinite(top)
    pair_known = depth[:, None] & depth[None, :]
    np.fill_diagonal(pair_known, False)          # self pairs are excluded by bounds, not costs
    with np.errstate(invalid="ignore"):
        below = (bottom[:, None] - top[None, :]) ** 2
        # the hidden floor is the floor plane, height 0
        below_hidden = bottom ** 2
        behind = problem.horizontal_gap ** 2 + weights.behind_extent_penalty * (
            (bottom[:, None] < bottom[None, :]) | (top[:, None] > top[None, :]))
    below = _neutral(below, pair_known)
    behind = _neutral(behind, pair_known)
    below_hidden = _neutral(below_hidden, depth)
    sc = np.concatenate([weights.vertical * below, weights.vertical * below_hidden[:, None],
                         weights.horizontal * behind, np.zeros((n, 1)),     # hidden from behind: V = 0
                         np.zeros((n, 1))], axis=1)
    data_s = -np.log(np.maximum(problem.support_prob, _EPS))
    if weights.hidden_below is not None and n:
        data_s[:, n] = weights.hidden_below / n     # the reference's rho2 / R
    theta_s = weights.support_data * data_s + sc
    theta_m = weights.structure_data * -np.log(np.maximum(problem.structure_prob, _EPS))
    theta_m[:, GROUND - 1] += weights.global_ground * ground_violations(bottom, weights)
    theta_w_vis = weights.transition * problem.transition
    theta_w_hid = weights.transition * problem.transition[:, :, GROUND - 1]
    return Coefficients(theta_s=theta_s, theta_m=theta_m, theta_w_vis=theta_w_vis, theta_w_hid=theta_w_hid,
                        hidden_floor_exclusive=weights.hidden_floor_exclusive)


def ground_violations(bottom: np.ndarray, weights: EnergyWeights) -> np.ndarray:
    """How often (7.8) charges ``kappa`` if region ``i`` is ground, per region.

    Reference form (default): 1 if ``H_i^b`` lies more than ``ground_margin`` above the lowest
    region's bottom, else 0. Thesis form (``global_ground_per_region``): the number of regions
    ``j`` with ``H_i^b > H_j^b + margin``. A region without depth gets the mean over the regions
    with depth (its expected charge), not 0.
    """
    known = np.isfinite(bottom)
    out = np.zeros(len(bottom))
    if not known.any():
        return out
    b = bottom[known]
    if weights.global_ground_per_region:
        charge = (b[:, None] > b[None, :] + weights.ground_margin).sum(axis=1).astype(float)
    else:
        charge = (b > b.min() + weights.ground_margin).astype(float)
    out[known] = charge
    out[~known] = charge.mean()
    return out


def energy(labelling: Labelling, coef: Coefficients) -> float:
    """Energy (7.9) of an integral labelling (infinite if it breaks a hard constraint)."""
    n = len(labelling.structure)
    total = 0.0
    for i in range(n):
        k = int(labelling.option[i])
        u = int(labelling.structure[i]) - 1
        supporter, t = decode_option(k, n)
        if (supporter == 0) != (u == GROUND - 1) or supporter == i + 1:
            return float("inf")
        total += coef.theta_s[i, k] + coef.theta_m[i, u]
        if supporter > 0:
            total += coef.theta_w_vis[t - 1, u, int(labelling.structure[supporter - 1]) - 1]
        elif supporter == -1:
            total += coef.theta_w_hid[t - 1, u]
    if coef.hidden_floor_exclusive and n:
        rows = labelling.support_rows()
        any_ground = bool((labelling.structure == GROUND).any())
        if any_ground and any(s == -1 for s, _ in rows):
            return float("inf")
        if not any_ground and not any(r == (-1, 1) for r in rows):
            return float("inf")
    return float(total)


@dataclass
class LinearProgram:
    """The LP (7.9)-(7.14', 7.16) in matrix form: ``min c.x`` s.t. ``lo <= A x <= hi``, ``0 <= x <= ub``."""

    c: np.ndarray
    a: sp.csc_matrix
    lo: np.ndarray
    hi: np.ndarray
    ub: np.ndarray
    n_regions: int
    #: the variables the solver sees (the rest are dominated and fixed at 0; None = all)
    keep: np.ndarray | None = None
    #: variables of (7.9) proper; an auxiliary variable may follow (hidden-floor constraints)
    n_main: int | None = None

    # variable blocks (offsets into x)
    @property
    def n_options(self) -> int:
        return 2 * self.n_regions + 3

    @property
    def m_offset(self) -> int:
        return self.n_regions * self.n_options

    @property
    def w_offset(self) -> int:
        return self.m_offset + 4 * self.n_regions


@dataclass(frozen=True)
class _Structure:
    """The data-independent part of the LP of ``R`` regions: variable indices, bounds, the
    constraint matrix (CSC, read-only) and its row bounds. Built once per ``(R, hidden-floor
    constraints)`` and reused (:func:`_structure`); only the objective and the pruning change
    from frame to frame."""

    s_idx: np.ndarray
    m_idx: np.ndarray
    wv_idx: np.ndarray
    wh_idx: np.ndarray
    wg_idx: np.ndarray
    n_vars: int
    n_main: int
    ub: np.ndarray
    a: sp.csc_matrix
    lo: np.ndarray
    hi: np.ndarray


@functools.lru_cache(maxsize=4)
def _structure(n: int, exclusive: bool) -> _Structure:
    """The constraint structure of (7.10)-(7.14') (and the hidden-floor rows) for ``n`` regions.

    Only the last few region counts are kept (~32 R^2 variables each: tens of MB at R = 200);
    frames with the same R (benchmarks, repeated predictions) reuse it."""
    k_opts = 2 * n + 3
    ground_k = 2 * (n + 1)
    # --- variable indices ----------------------------------------------------------------
    s_idx = np.arange(n * k_opts).reshape(n, k_opts)
    m_idx = n * k_opts + np.arange(4 * n).reshape(n, 4)
    base = n * k_opts + 4 * n
    # visible supporters: (i, t, j, u, v)
    wv_idx = base + np.arange(n * 2 * n * 16).reshape(n, 2, n, 4, 4)
    base += wv_idx.size
    wh_idx = base + np.arange(n * 2 * 4).reshape(n, 2, 4)        # hidden: (i, t, u)
    base += wh_idx.size
    wg_idx = base + np.arange(n * 4).reshape(n, 4)              # ground: (i, u)
    n_vars = base + wg_idx.size

    ub = np.ones(n_vars)
    own = np.arange(n)
    ub[s_idx[own, own]] = 0.0                 # not supported by itself from below ...
    ub[s_idx[own, n + 1 + own]] = 0.0         # ... or from behind
    ub[wv_idx[own, :, own].ravel()] = 0.0
    ub[wg_idx[:, [u - 1 for u in STRUCTURE_CLASSES if u != GROUND]].ravel()] = 0.0

    rows, cols, vals, lo, hi = [], [], [], [], []
    row = 0

    def add(r, cidx, v):
        rows.append(np.asarray(r).ravel())
        cols.append(np.asarray(cidx).ravel())
        vals.append(np.broadcast_to(v, np.asarray(cidx).shape).ravel().astype(float))

    # (7.10) one support option and one class per region
    add(np.repeat(row + own, k_opts), s_idx, 1.0)
    row += n
    add(np.repeat(row + own, 4), m_idx, 1.0)
    row += n
    lo += [np.ones(2 * n)]
    hi += [np.ones(2 * n)]
    # (7.12) s[i, ground] = m[i, ground]
    add(row + own, s_idx[:, ground_k], 1.0)
    add(row + own, m_idx[:, GROUND - 1], -1.0)
    row += n
    lo += [np.zeros(n)]
    hi += [np.zeros(n)]
    # (7.13) sum_{u,v} w[i,k,u,v] = s[i,k] for every option k
    r13 = row + np.arange(n * k_opts).reshape(n, k_opts)
    vis_k = np.concatenate([np.arange(n), n + 1 + np.arange(n)])          # (2n,) option of (t, j)
    r_vis = r13[:, vis_k].reshape(n, 2, n)
    add(np.broadcast_to(r_vis[..., None, None], wv_idx.shape), wv_idx, 1.0)
    r_hid = r13[:, [n, 2 * n + 1]]                                          # (n, 2)
    add(np.broadcast_to(r_hid[..., None], wh_idx.shape), wh_idx, 1.0)
    add(np.broadcast_to(r13[:, ground_k][:, None], wg_idx.shape), wg_idx, 1.0)
    add(r13, s_idx, -1.0)
    row += n * k_opts
    lo += [np.zeros(n * k_opts)]
    hi += [np.zeros(n * k_opts)]
    # (7.14) sum_{k,v} w[i,k,u,v] <= m[i,u]
    r14 = row + np.arange(n * 4).reshape(n, 4)
    add(np.broadcast_to(r14[:, None, None, :, None], wv_idx.shape), wv_idx, 1.0)
    add(np.broadcast_to(r14[:, None, :], wh_idx.shape), wh_idx, 1.0)
    add(r14, wg_idx, 1.0)
    add(r14, m_idx, -1.0)
    row += 4 * n
    lo += [np.full(4 * n, -np.inf)]
    hi += [np.zeros(4 * n)]
    # (7.14') sum_{t,u} w[i,(j,t),u,v] <= m[j,v]
    r14b = row + np.arange(n * n * 4).reshape(n, n, 4)                    # (i, j, v)
    add(np.broadcast_to(r14b[:, None, :, None, :], wv_idx.shape), wv_idx, 1.0)
    add(r14b, np.broadcast_to(m_idx[None, :, :], (n, n, 4)), -1.0)
    row += n * n * 4
    lo += [np.full(n * n * 4, -np.inf)]
    hi += [np.zeros(n * n * 4)]

    n_main = n_vars
    if exclusive:
        # the reference's hidden-floor constraints "s[i, h] + m[k, ground] <= 1 for all i, k" (both
        # types) and "sum_i s[i, below h] + m[i, ground] >= 1", the first with an auxiliary
        # g >= m[k, ground] (k = 1..R), s[i, h] + g <= 1: the same feasible set, 3R rows for 2R^2
        g = n_vars
        n_vars += 1
        ub = np.append(ub, 1.0)
        add(row + own, m_idx[:, GROUND - 1], 1.0)
        add(row + own, np.full(n, g), -1.0)
        row += n
        lo += [np.full(n, -np.inf)]
        hi += [np.zeros(n)]
        for hidden_k in (n, 2 * n + 1):
            add(row + own, s_idx[:, hidden_k], 1.0)
            add(row + own, np.full(n, g), 1.0)
            row += n
            lo += [np.full(n, -np.inf)]
            hi += [np.ones(n)]
        add(np.full(n, row), s_idx[:, n], 1.0)
        add(np.full(n, row), m_idx[:, GROUND - 1], 1.0)
        row += 1
        lo += [np.ones(1)]
        hi += [np.full(1, np.inf)]

    a = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(row, n_vars))
    out = _Structure(s_idx=s_idx, m_idx=m_idx, wv_idx=wv_idx, wh_idx=wh_idx, wg_idx=wg_idx, n_vars=n_vars,
                     n_main=n_main, ub=ub, a=a, lo=np.concatenate(lo), hi=np.concatenate(hi))
    for array in (s_idx, m_idx, wv_idx, wh_idx, wg_idx, out.ub, out.lo, out.hi, a.data, a.indices, a.indptr):
        array.flags.writeable = False          # shared between calls: never modified in place
    return out


def build_lp(coef: Coefficients, *, prune: bool = True) -> LinearProgram:
    """Assemble the sparse LP of the module docstring (vectorised; no per-variable API calls).

    The constraint matrix depends only on ``R`` and on the hidden-floor constraints, so it is
    built once and reused (:func:`_structure`); the objective is filled in per frame. ``prune``
    hands the solver only the (option, class) cases :func:`dominated_cases` cannot rule out (an
    exact reduction: same optimum, same objective)."""
    n = coef.theta_s.shape[0]
    st = _structure(n, bool(coef.hidden_floor_exclusive))
    s_idx, m_idx, wv_idx, wh_idx, ub, n_vars = st.s_idx, st.m_idx, st.wv_idx, st.wh_idx, st.ub, st.n_vars
    c = np.zeros(n_vars)
    c[s_idx.ravel()] = coef.theta_s.ravel()
    c[m_idx.ravel()] = coef.theta_m.ravel()
    c[wv_idx.ravel()] = np.broadcast_to(coef.theta_w_vis[None, :, None, :, :], wv_idx.shape).ravel()
    c[wh_idx.ravel()] = np.broadcast_to(coef.theta_w_hid[None, :, :], wh_idx.shape).ravel()
    keep = None
    if prune:
        cases = dominated_cases(coef)                                        # (n, 2, n, 4)
        drop = np.zeros(n_vars, bool)
        vis_s = np.stack([s_idx[:, :n], s_idx[:, n + 1: 2 * n + 1]], axis=1)  # (n, 2, n)
        drop[vis_s[cases.all(axis=-1)]] = True
        drop[wv_idx[cases].ravel()] = True                                   # w[i, t, j, u, :] of a dominated u
        drop |= ub == 0.0                                                      # fixed at 0 anyway
        keep = np.flatnonzero(~drop)
    return LinearProgram(c=c, a=st.a, lo=st.lo, hi=st.hi, ub=ub, n_regions=n, keep=keep, n_main=st.n_main)


def dominated_cases(coef: Coefficients) -> np.ndarray:
    """``(R, 2, R, 4)``: visible support options (i supported by j, type t) with i's class u
    that no optimum uses (the LP variables ``w[i, (j, t), u, :]``).

    Only region ``i``'s own terms depend on its support option: ``theta_s[i, k]`` plus one
    transition cost ``theta_w[t_k, M_i, M_j]``. For a fixed class ``u`` of ``i``, if option
    ``k``'s cheapest case ``theta_s[i, k] + min_v theta_w[t_k, u, v]`` costs more than the
    dearest case of i's best visible option for that ``u``, ``k*(u)`` (``theta_s[i, k*] + max_v
    theta_w[t_k*, u, v]``), moving the mass of ``w[i, k, u, :]`` to ``k*(u)`` lowers the energy,
    in the integer program and in its relaxation alike: the moved mass keeps its ``u`` (7.14
    unchanged), and the supporter side has room (``sum_v m[j*, v] = 1`` while ``i``'s mass on
    ``j*`` stays at most 1; 7.14'). Hidden and ground options are never dropped (the hidden-floor
    constraints only involve those). Dropping such cases therefore changes neither optimum;
    real frames drop most pairs this way.
    """
    n = coef.theta_s.shape[0]
    vis = np.stack([coef.theta_s[:, :n], coef.theta_s[:, n + 1: 2 * n + 1]], axis=1)   # (n, 2, n)
    own = np.arange(n)
    vis = vis.copy()
    vis[own, :, own] = np.inf                                                          # no self support
    w_min = coef.theta_w_vis.min(axis=2)                                               # (2, 4): per (t, u)
    w_max = coef.theta_w_vis.max(axis=2)
    lower = vis[..., None] + w_min[None, :, None, :]                                   # (n, 2, n, 4)
    upper = (vis[..., None] + w_max[None, :, None, :]).min(axis=(1, 2))                # (n, 4)
    return lower > upper[:, None, None, :] + 1e-9


def dominated_options(coef: Coefficients) -> np.ndarray:
    """``(R, 2, R)`` visible support options that no optimum uses, whatever i's class
    (:func:`dominated_cases` for every ``u``)."""
    return dominated_cases(coef).all(axis=-1)


@dataclass
class LPResult:
    """Solution of one frame's LP and its rounding."""

    labelling: Labelling
    x: np.ndarray
    objective: float
    tight: bool
    max_fractionality: float
    n_variables: int
    n_constraints: int
    seconds: float
    #: regions whose rounded support :func:`repair_hidden_floor` changed (0 when tight)
    repaired: int = 0


#: GLOP settings for the unpruned LP: the dual simplex (faster than GLOP's default primal on this
#: LP) with presolve
GLOP_PARAMETERS = "use_dual_simplex: true"
#: GLOP settings for the pruned LP once :func:`_folded` has removed its single-entry rows: what
#: presolve still finds no longer pays for itself (R = 60: ~68 vs ~90 ms with presolve; the
#: solutions were identical on the bench problems and the LP tests hold)
GLOP_PARAMETERS_FOLDED = "use_dual_simplex: true, use_preprocessing: false"


def _folded(lp: LinearProgram) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                        np.ndarray]:
    """The pruned LP's kept columns with single-entry rows folded into variable bounds
    (``lo <= a x_j <= hi`` is ``lo / a <= x_j <= hi / a``, sides swapped for ``a < 0``) and the
    columns that leaves fixed at 0 dropped, repeated to a fixed point; rows left empty are
    ``0 = 0`` (or ``0 <= x``) and go. The same LP (same feasible set and objective), handed to
    the solver smaller: pruning leaves ~2/3 of the rows with one entry, which GLOP's presolve
    would otherwise remove itself (~15 % of the solve at R = 60; the same solution, tested).
    Returns ``a`` (CSR), ``c``, the bounds ``lb``, ``ub``, the row bounds ``lo``, ``hi`` and
    the columns' indices into the full ``x``."""
    keep = lp.keep
    a = sp.csc_matrix(lp.a)[:, keep].tocsr()
    c, ub = lp.c[keep], lp.ub[keep].copy()
    lb = np.zeros(c.size)
    lo, hi = lp.lo, lp.hi
    while True:
        nnz = np.diff(a.indptr)
        single = np.flatnonzero(nnz == 1)
        if single.size:
            col = a.indices[a.indptr[single]]
            val = a.data[a.indptr[single]]
            low, high = lo[single] / val, hi[single] / val
            np.maximum.at(lb, col, np.where(val > 0, low, high))
            np.minimum.at(ub, col, np.where(val > 0, high, low))
        used = nnz > 1
        a, lo, hi = a[used], lo[used], hi[used]
        zero = (ub <= 0.0) & (lb >= 0.0)
        if not zero.any():
            return a, c, lb, ub, lo, hi, keep
        live = np.flatnonzero(~zero)
        a = a.tocsc()[:, live].tocsr()
        c, lb, ub, keep = c[live], lb[live], ub[live], keep[live]


def solve_lp(lp: LinearProgram, solver: str = "glop", parameters: str | None = None) -> tuple[np.ndarray, float]:
    """Solve the LP with OR-Tools (``glop``, ``highs`` or ``pdlp``); return ``x`` and the objective.

    ``parameters`` are solver-specific settings in OR-Tools' text format (default for GLOP:
    :data:`GLOP_PARAMETERS`, or :data:`GLOP_PARAMETERS_FOLDED` for a pruned LP, which is solved
    in its :func:`_folded` form).
    """
    from ortools.linear_solver.python import model_builder_helper as mbh

    keep = lp.keep
    if keep is not None:
        a, c, lb, ub, lo, hi, keep = _folded(lp)
    else:
        a, c, ub, lo, hi = sp.csr_matrix(lp.a), lp.c, lp.ub, lp.lo, lp.hi
        lb = np.zeros(c.size)
    model = mbh.ModelBuilderHelper()
    model.fill_model_from_sparse_data(lb, ub, c, lo, hi, a)
    engine = mbh.ModelSolverHelper(solver)
    if not engine.solver_is_supported():
        raise DependencyError(f"OR-Tools was built without the {solver!r} LP solver", field="solver",
                              expected="glop, highs or pdlp", got=solver)
    if parameters is None and solver == "glop":
        parameters = GLOP_PARAMETERS if lp.keep is None else GLOP_PARAMETERS_FOLDED
    if parameters:
        engine.set_solver_specific_parameters(parameters)
    engine.solve(model)
    status = engine.status()
    if status != mbh.SolveStatus.OPTIMAL:
        raise NyudError(f"the support LP was not solved to optimality ({status})", field="solver",
                        expected="OPTIMAL", got=str(status))
    x = np.asarray(engine.variable_values())
    if keep is not None:
        full = np.zeros(lp.c.size)
        full[keep] = x
        x = full
    return x, float(engine.objective_value())


def round_solution(lp: LinearProgram, x: np.ndarray) -> Labelling:
    """Section 7.2.2's rounding: most likely class; ground regions ``S = g``, others their most
    likely non-ground support option."""
    n = lp.n_regions
    s = x[: lp.m_offset].reshape(n, lp.n_options)
    m = x[lp.m_offset: lp.w_offset].reshape(n, 4)
    structure = np.argmax(m, axis=1) + 1
    option = np.argmax(s[:, :-1], axis=1)
    option[structure == GROUND] = lp.n_options - 1
    return Labelling(option=option, structure=structure)


def _option_costs(coef: Coefficients, lab: Labelling, i: int) -> np.ndarray:
    """Region ``i``'s own energy terms for every support option, its class fixed:
    ``theta_s[i, k]`` plus the transition to the supporter's class (the only terms that depend
    on i's option); self support and the ground option are infinite."""
    n = coef.theta_s.shape[0]
    u = int(lab.structure[i]) - 1
    cost = coef.theta_s[i].astype(np.float64).copy()
    supporter_class = lab.structure - 1
    for t in (0, 1):
        base = t * (n + 1)
        cost[base: base + n] += coef.theta_w_vis[t, u, supporter_class]
        cost[base + i] = np.inf
        cost[base + n] += coef.theta_w_hid[t, u]
    cost[2 * (n + 1)] = np.inf
    return cost


def repair_hidden_floor(lab: Labelling, coef: Coefficients) -> tuple[Labelling, int]:
    """Make a rounded labelling satisfy the hidden-floor constraints; returns it and the number
    of regions whose support changed.

    Rounding a fractional LP solution (section 7.2.2: each region's most likely class and
    support) can break the reference's hidden-floor constraints (:class:`EnergyWeights`): a
    region rounded to the ground while another is rounded to the hidden supporter, or no ground
    and nobody on the hidden floor. The repair changes supports only, never classes, each time
    by the least energy (a region's own terms, :func:`_option_costs`):

    - some region is ground: every region on the hidden floor moves to its cheapest visible
      supporter (either type);
    - no region is ground and none is below the hidden floor: the region whose move to "below
      the hidden floor" costs least moves there.

    An integral LP optimum satisfies the constraints already and is returned unchanged.
    """
    n = len(lab.structure)
    if not coef.hidden_floor_exclusive or n == 0:
        return lab, 0
    option = lab.option.copy()
    hidden = (n, 2 * n + 1)
    ground = lab.structure == GROUND
    changed = 0
    if ground.any():
        for i in np.flatnonzero(np.isin(option, hidden)):
            cost = _option_costs(coef, lab, int(i))
            cost[list(hidden)] = np.inf
            if np.isfinite(cost).any():                # n = 1 has no visible supporter: leave it
                option[i] = int(np.argmin(cost))
                changed += 1
    elif not (option == n).any():
        delta = np.full(n, np.inf)
        for i in range(n):
            cost = _option_costs(coef, lab, i)
            delta[i] = cost[n] - cost[int(option[i])]
        i = int(np.argmin(delta))
        option[i] = n
        changed = 1
    return Labelling(option=option, structure=lab.structure), changed


def infer(problem: SupportProblem, weights: EnergyWeights | None = None, *, solver: str = "glop",
          tolerance: float = 1e-6, prune: bool = True) -> LPResult:
    """Minimise the energy of one frame by LP relaxation and rounding (``prune``: drop the
    dominated (option, class) variables, :func:`build_lp`)."""
    weights = weights or EnergyWeights()
    t0 = time.perf_counter()
    coef = coefficients(problem, weights)
    if problem.n_regions == 0:
        return LPResult(Labelling(np.zeros(0, int), np.zeros(0, int)), np.zeros(0), 0.0, True, 0.0, 0, 0, 0.0)
    lp = build_lp(coef, prune=prune)
    x, objective = solve_lp(lp, solver)
    labelling, repaired = repair_hidden_floor(round_solution(lp, x), coef)
    main = x[: lp.n_main] if lp.n_main is not None else x       # not the auxiliary variable
    frac = float(np.max(np.minimum(np.abs(main), np.abs(1 - main)))) if main.size else 0.0
    return LPResult(labelling=labelling, x=x, objective=objective, tight=frac <= tolerance,
                    max_fractionality=frac, n_variables=int(lp.c.size), n_constraints=int(lp.a.shape[0]),
                    seconds=time.perf_counter() - t0, repaired=repaired)
