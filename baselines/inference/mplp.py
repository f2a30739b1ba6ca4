"""The joint exemplar model of thesis §6.2 (eq. 6.9) and its MPLP dual decomposition (§6.2.1, App. A).

Variables (thesis notation): ``E_m ∈ {0..K}`` the class of exemplar ``m`` (0 = not selected) and
``P_i ∈ L`` the label of pixel (or superpixel) ``i``. Here ``L`` is a list of labels: label 0 is
*void* (eq. 6.11, ``P_i = 0``: the pixel is left unexplained) and label ``l ≥ 1`` is the pair
``ζ(m, c) = (label_exemplar[l], label_class[l])``. The score maximised is eq. 6.9

.. math::

   S(Y) = Σ_m φ^{ex}_m(E_m) + Σ_i φ^{pix}_i(P_i) + φ^{tree}(E) + Σ_m φ^{agree}_m(E_m, P)
          + Σ_k φ^{card}_k(E) + Σ_{ij} φ^{pair}_{ij}(P_i, P_j)

(6.10–6.15), written directly in :meth:`JointExemplarEnergy.score`; ``energy = -score`` is the
cost the :class:`~nyud.baselines.inference.result.SolveResult` convention minimises
(``+inf`` when a hard constraint 6.12/6.13 is violated). Pruned labels (§6.3) are ``-inf`` entries
of the unary tables; void and ``E_m = 0`` must stay finite.

Inference (:func:`solve_mplp`) is MPLP block-coordinate descent on the dual 6.16 with the
messages of Appendix A: the coarse tree messages ``λ_m(F_m)`` (A.7, ``F_m = [E_m ≥ 1]``), the
agreement messages ``λ'_m(E_m)`` and ``δ'_{mi}(Q^m_i)`` on the partitioned label space
``Q^m = {q_1..q_K, β}`` (A.4), the binary cardinality messages ``λ''_{km}(A^k_m)``
(A.5, ``A^k_m = [E_m = k]``) and the pairwise messages ``δ_{fi}(P_i)`` (A.11). Every block is a
star update ``λ_{fi}(x_i) = -λ^{-f}_i(x_i) + max-marginal_f(x_i) / |f|`` (A.10, A.18, A.19, A.21,
A.22), whose max-marginals are computed exactly:

- tree (A.3, A.7): :func:`tree_max_marginals`, the max-sum pass over the tree (two sweeps);
- agreement (Algorithm 2, O(NK) per exemplar, O(NMK + M) in all): :func:`agreement_max_marginals`;
- cardinality (Algorithm 3, by sorting): :func:`cardinality_max_marginals`;
- pairwise Potts (Algorithm 4, top-two labels): :func:`potts_max_marginals`, vectorised over a
  matching of edges (edges of one colour share no node, so their updates are independent).

The dual never increases (each star update is an exact block minimisation of 6.16). After each
pass a primal labelling is decoded (exemplars by the incomplete tree cut on the exemplar beliefs,
pixels by their beliefs restricted to the selected exemplars, empty exemplars dropped) and scored
directly, beside one candidate decoded from the potentials alone
(:meth:`_State.decode_from_unaries`); the best one is finally refined by alpha-expansion of its pixels among its exemplars
(:mod:`nyud.baselines.inference.expansion`, kept only if the score rises). Orientation: internally the thesis's maximisation; the result reports
``energy = -score`` and ``bound = -dual`` (a lower bound on the minimum energy).

One deliberate restriction: agreement factor ``m`` is defined over the pixels that have at least
one label of exemplar ``m`` (its *support*). Other pixels can only take ``β`` for it, so leaving
them out changes neither the potential nor the bound, and makes ``|f|`` (the ``1/(N+1)`` of A.18)
``|support| + 1``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from nyud.baselines.inference.expansion import alpha_expansion
from nyud.baselines.inference.potts import PottsEnergy
from nyud.baselines.inference.result import SolveResult
from nyud.baselines.inference.tree_cut import node_depths, tree_cut_dp

NEG = -np.inf


# ----------------------------------------------------------------------------------------------
# the energy object (eqs. 6.9-6.15)


@dataclass(frozen=True)
class JointExemplarEnergy:
    """One image's joint model (eq. 6.9) as arrays; scores are maximised (thesis orientation).

    Attributes
    ----------
    parent
        ``(M,)`` the segmentation tree over the exemplars, -1 for roots (eq. 6.12's paths).
    exemplar_score
        ``(M, K+1)`` ``φ^{ex}_m(E_m)`` (6.10); column 0 (not selected) must be finite (0 in the
        thesis), ``-inf`` prunes a class (§6.3.1).
    pixel_score
        ``(N, L)`` ``φ^{pix}_i(P_i)`` (6.11); column 0 (void) must be finite, ``-inf`` prunes a
        pixel-to-exemplar label (§6.3.2).
    label_exemplar, label_class
        ``(L,)`` ``μ(l)`` and ``κ(l)``; label 0 is void (``-1``, ``0``); the other labels are
        distinct pairs with class ``1..K``.
    edges
        ``(F, 2)`` neighbouring pixel pairs.
    pair_score
        ``(F,)`` ``w_pair^T f^{pair}_{ij}``: the score when ``P_i ≠ P_j`` (6.15; ≤ 0 penalises).
    cardinality_score
        ``(K, B+1)`` ``w_{b,k}`` (6.14) for ``b = 0..B`` instances of class ``k+1``; counts above
        ``B`` take column ``B``. Must be finite.
    """

    parent: np.ndarray
    exemplar_score: np.ndarray
    pixel_score: np.ndarray
    label_exemplar: np.ndarray
    label_class: np.ndarray
    edges: np.ndarray
    pair_score: np.ndarray
    cardinality_score: np.ndarray

    def __post_init__(self) -> None:
        conv = {
            "parent": np.int64, "exemplar_score": np.float64, "pixel_score": np.float64,
            "label_exemplar": np.int64, "label_class": np.int64, "edges": np.int64,
            "pair_score": np.float64, "cardinality_score": np.float64,
        }
        for name, dtype in conv.items():
            a = np.array(getattr(self, name), dtype=dtype)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        m, k1 = self.exemplar_score.shape
        n, nl = self.pixel_score.shape
        if self.parent.shape != (m,):
            raise ValueError(f"parent must be ({m},), got {self.parent.shape}")
        if self.label_exemplar.shape != (nl,) or self.label_class.shape != (nl,):
            raise ValueError("label_exemplar/label_class must have one entry per pixel label")
        if self.label_exemplar[0] != -1 or self.label_class[0] != 0:
            raise ValueError("label 0 must be void (exemplar -1, class 0)")
        ex, cl = self.label_exemplar[1:], self.label_class[1:]
        if np.any((ex < 0) | (ex >= m)) or np.any((cl < 1) | (cl >= k1)):
            raise ValueError("labels 1.. must name an exemplar 0..M-1 and a class 1..K")
        if np.unique(ex * k1 + cl).size != ex.size:
            raise ValueError("labels must be distinct (exemplar, class) pairs")
        if not np.all(np.isfinite(self.exemplar_score[:, 0])) or not np.all(np.isfinite(self.pixel_score[:, 0])):
            raise ValueError("E_m = 0 and the void pixel label must have finite scores")
        if np.any(np.isnan(self.exemplar_score)) or np.any(np.isnan(self.pixel_score)) or np.any(self.pixel_score == np.inf) or np.any(self.exemplar_score == np.inf):
            raise ValueError("scores must be finite or -inf")
        if self.edges.shape != (self.pair_score.size, 2) or (self.edges.size and (self.edges.min() < 0 or self.edges.max() >= n)):
            raise ValueError("edges must be (F, 2) pixel indices with one pair_score each")
        if self.cardinality_score.ndim != 2 or self.cardinality_score.shape[0] != k1 - 1 or not np.all(np.isfinite(self.cardinality_score)):
            raise ValueError(f"cardinality_score must be finite (K={k1 - 1}, B+1)")

    @property
    def num_exemplars(self) -> int:
        return self.exemplar_score.shape[0]

    @property
    def num_classes(self) -> int:
        return self.exemplar_score.shape[1] - 1

    def cardinality(self, k: int, count: np.ndarray | int) -> np.ndarray:
        """``w_{b,k}`` for class ``k`` (1-based) and counts ``b`` (6.14)."""
        row = self.cardinality_score[k - 1]
        return row[np.minimum(np.asarray(count), row.size - 1)]

    def score(self, exemplar_labels: np.ndarray, pixel_labels: np.ndarray) -> float:
        """Eq. 6.9 evaluated term by term; ``-inf`` if 6.12 or 6.13 is violated or a pruned state is used."""
        e = np.asarray(exemplar_labels, dtype=np.int64)
        p = np.asarray(pixel_labels, dtype=np.int64)
        m_count = self.num_exemplars
        total = float(self.exemplar_score[np.arange(m_count), e].sum())          # 6.10
        total += float(self.pixel_score[np.arange(p.size), p].sum())             # 6.11
        if not np.isfinite(total):
            return NEG
        # 6.12: at most one selected region on each leaf-to-root path
        depth_order = np.argsort(node_depths(self.parent), kind="stable")
        above = np.zeros(m_count, dtype=np.int64)  # selected strict ancestors
        for v in depth_order:
            par = self.parent[v]
            if par >= 0:
                above[v] = above[par] + (e[par] >= 1)
        if np.any((e >= 1) & (above >= 1)):
            return NEG
        # 6.13: pixel-exemplar agreement
        used = p > 0
        mu, kappa = self.label_exemplar[p[used]], self.label_class[p[used]]
        if np.any(e[mu] != kappa):  # pixel on an unselected exemplar, or on the wrong class
            return NEG
        has_pixel = np.zeros(m_count, dtype=bool)
        has_pixel[mu] = True
        if np.any((e >= 1) & ~has_pixel):
            return NEG
        # 6.14
        for k in range(1, self.num_classes + 1):
            total += float(self.cardinality(k, int(np.sum(e == k))))
        # 6.15
        if self.edges.size:
            diff = p[self.edges[:, 0]] != p[self.edges[:, 1]]
            total += float(self.pair_score[diff].sum())
        return total

    def energy(self, exemplar_labels: np.ndarray, pixel_labels: np.ndarray) -> float:
        """``-score`` (the minimised cost of :class:`SolveResult`); ``+inf`` when infeasible."""
        return -self.score(exemplar_labels, pixel_labels)


# ----------------------------------------------------------------------------------------------
# exact max-marginals of the Appendix A subproblems


def tree_max_marginals(parent: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> np.ndarray:
    """``(M, 2)`` max-marginals of ``max_F [φ^{tree}(F) + Σ_m s_{F_m}(m)]`` (A.3, A.7, A.16–A.17).

    ``F_m ∈ {0, 1}`` with at most one ``F_m = 1`` per leaf-to-root path (6.12). This is the
    max-sum pass over the three-state chain of A.3 (0: neither ``m`` nor an ancestor selected,
    1: an ancestor selected, 2: ``m`` selected) written as two sweeps:

    - up: ``U(v) = max(s1(v) + Z(v) - s0(v), s0(v) + Σ_{c} U(c))`` with ``Z(v)`` the all-zero
      score of ``v``'s subtree (state 0 or 2 at ``v``);
    - down: ``D(c) = D(p) + s0(p) + Σ_{c' ≠ c} U(c')`` (nothing above ``c`` selected) and
      ``A(c) = max(A(p), MM1(p))`` (some ancestor selected: state 1 of A.3).

    Then ``MM1(v) = D(v) + s1(v) + Z(v) - s0(v)`` (= ``H_m(2)``) and
    ``MM0(v) = max(D(v) + s0(v) + Σ_c U(c), A(v))`` (= ``max(H_m(0), H_m(1))``). ``s0`` must be
    finite; ``s1`` may be ``-inf``.
    """
    par = np.asarray(parent, dtype=np.int64)
    s0 = np.asarray(s0, dtype=np.float64)
    s1 = np.asarray(s1, dtype=np.float64)
    n = par.size
    depth = node_depths(par)
    levels = [np.flatnonzero(depth == d) for d in range(int(depth.max()) + 1)] if n else []
    zsum = s0.copy()
    usum = np.zeros(n)  # Σ_children U
    up = np.zeros(n)
    for lev in reversed(levels):
        up[lev] = np.maximum(s1[lev] + zsum[lev] - s0[lev], s0[lev] + usum[lev])
        p = par[lev]
        has = p >= 0
        np.add.at(zsum, p[has], zsum[lev[has]])
        np.add.at(usum, p[has], up[lev[has]])
    roots = par < 0
    root_total = up[roots].sum()
    down = np.zeros(n)
    anc = np.full(n, NEG)
    mm1 = np.zeros(n)
    for lev in levels:
        p = par[lev]
        has = p >= 0
        r = lev[~has]
        down[r] = root_total - up[r]  # the other trees of a forest
        c, pc = lev[has], p[has]
        down[c] = down[pc] + s0[pc] + usum[pc] - up[c]
        anc[c] = np.maximum(anc[pc], mm1[pc])
        mm1[lev] = down[lev] + s1[lev] + zsum[lev] - s0[lev]
    mm0 = np.maximum(down + s0 + usum, anc)
    return np.stack([mm0, mm1], axis=1)


def agreement_max_marginals(e: np.ndarray, gq: np.ndarray, gb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Max-marginals of one agreement subproblem (6.13, A.6, Algorithm 2), vectorised.

    ``max_{E, Q} [φ^{agree}(E, Q) + e(E) + Σ_i g_i(Q_i)]`` with ``e`` ``(K+1,)``, ``gq`` ``(N, K)``
    the scores of ``Q_i = q_c`` (may be ``-inf``) and ``gb`` ``(N,)`` of ``Q_i = β`` (finite).
    Feasible: ``E = 0`` with every ``Q_i = β``, or ``E = c`` with every ``Q_i ∈ {q_c, β}`` and at
    least one ``q_c``. With ``T(c) = Σ_i max(gq_ic, gb_i)`` and ``d_ic = gq_ic - gb_i``:
    ``v_0 = e(0) + Σ_i gb_i``, ``v_c = e(c) + T(c) + min(0, max_i d_ic)`` (Algorithm 2's ``ρ_c``).

    Returns
    -------
    mm_e : ``(K+1,)`` max-marginal of each ``E``.
    mm_q : ``(N, K)`` of ``Q_i = q_c``: ``e(c) + T(c) - max(gq_ic, gb_i) + gq_ic``.
    mm_b : ``(N,)`` of ``Q_i = β``: ``max(v_0, max_c [e(c) + T(c) - max(gq_ic, gb_i) + gb_i
    + min(0, max_{j≠i} d_jc)])`` (top two of ``d`` per class).
    """
    e = np.asarray(e, dtype=np.float64)
    gq = np.asarray(gq, dtype=np.float64)
    gb = np.asarray(gb, dtype=np.float64)
    n, k = gq.shape
    best = np.maximum(gq, gb[:, None])                 # (N, K)
    tot = best.sum(axis=0)                             # T(c)
    d = gq - gb[:, None]
    v0 = e[0] + gb.sum()
    mm_e = np.empty(k + 1)
    mm_e[0] = v0
    if n == 0:
        mm_e[1:] = NEG
        return mm_e, np.zeros((0, k)), np.zeros(0)
    top1_i = np.argmax(d, axis=0)
    top1 = d[top1_i, np.arange(k)]
    if n > 1:
        d2 = d.copy()
        d2[top1_i, np.arange(k)] = NEG
        top2 = d2.max(axis=0)
    else:
        top2 = np.full(k, NEG)
    mm_e[1:] = e[1:] + tot + np.minimum(0.0, top1)
    rest = e[1:][None, :] + tot[None, :] - best        # (N, K): others' best with E = c
    mm_q = rest + gq
    others_top = np.where(np.arange(n)[:, None] == top1_i[None, :], top2[None, :], top1[None, :])
    via_c = rest + gb[:, None] + np.minimum(0.0, others_top)
    mm_b = np.maximum(v0, via_c.max(axis=1))
    return mm_e, mm_q, mm_b


def agreement_value(e: np.ndarray, gq: np.ndarray, gb: np.ndarray) -> float:
    """The agreement subproblem's maximum alone (Algorithm 2's ``v*``): ``max(v_0, max_c v_c)``."""
    gq = np.asarray(gq, dtype=np.float64)
    gb = np.asarray(gb, dtype=np.float64)
    v0 = float(e[0] + gb.sum())
    if gq.shape[0] == 0:
        return v0
    tot = np.maximum(gq, gb[:, None]).sum(axis=0)
    top1 = (gq - gb[:, None]).max(axis=0)
    return max(v0, float(np.max(np.asarray(e[1:]) + tot + np.minimum(0.0, top1))))


def cardinality_max_marginals(w: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> np.ndarray:
    """``(M, 2)`` max-marginals of ``max_A [w_{Σ A} + Σ_m s_{A_m}(m)]`` (6.14, A.8, Algorithm 3).

    ``w`` ``(B+1,)`` (counts above ``B`` use ``w_B``); ``s0``, ``s1`` finite. Sort
    ``η = s1 - s0`` decreasing, prefix sums ``P_b``; the best with ``b`` members is
    ``Σ s0 + P_b + w_b``. For ``m`` at sorted rank ``r``:
    ``MM1 = Σ s0 + max(η_m + max_{b ≤ r+1} (P_{b-1} + w_b), max_{b ≥ r+2} (P_b + w_b))`` and
    ``MM0 = Σ s0 + max(max_{b ≤ r} (P_b + w_b), -η_m + max_{r+1 ≤ b ≤ M-1} (P_{b+1} + w_b))``.
    """
    s0 = np.asarray(s0, dtype=np.float64)
    s1 = np.asarray(s1, dtype=np.float64)
    m = s0.size
    w = np.asarray(w, dtype=np.float64)
    wb = w[np.minimum(np.arange(m + 1), w.size - 1)]  # w_0..w_M
    eta = s1 - s0
    order = np.argsort(-eta, kind="stable")
    rank = np.empty(m, dtype=np.int64)
    rank[order] = np.arange(m)
    pref = np.concatenate([[0.0], np.cumsum(eta[order])])   # P_0..P_M
    base = s0.sum()
    total = pref + wb                                        # best with b members, b = 0..M
    # MM1: b = 1..M; alpha_b = P_{b-1} + w_b (m among the first b), beta_b = P_b + w_b (m beyond)
    alpha = pref[:-1] + wb[1:]                               # index b-1
    alpha_pre = np.maximum.accumulate(alpha)                 # max over b = 1..b
    beta_suf = np.concatenate([np.maximum.accumulate(total[::-1])[::-1], [NEG]])  # max over b' ≥ b
    mm1 = base + np.maximum(eta + alpha_pre[rank], beta_suf[rank + 2])
    # MM0: b = 0..M-1; m excluded
    tot_pre = np.maximum.accumulate(total)                   # max over b ≤ r of P_b + w_b
    gamma = pref[2:] + wb[1:m] if m >= 2 else np.zeros(0)    # P_{b+1} + w_b, b = 1..M-1
    gamma_suf = np.concatenate([np.maximum.accumulate(gamma[::-1])[::-1], [NEG]]) if m >= 2 else np.array([NEG])
    # b ranges r+1..M-1 -> gamma index b-1 = r..M-2
    mm0 = base + np.maximum(tot_pre[rank], -eta + gamma_suf[np.minimum(rank, gamma_suf.size - 1)])
    return np.stack([mm0, mm1], axis=1)


def cardinality_dual(pb, lam_card, k: int) -> float:
    """The class-cardinality blocks' share of the dual (6.16): for each class ``kk`` the max of
    its max-marginals under the current messages, or the cardinality of 0 when no exemplar can
    take the class (shared by the dense reference and the sparse solver)."""
    total = 0.0
    for kk in range(1, k + 1):
        lam = lam_card[kk - 1]
        if lam.size == 0:
            total += float(pb.cardinality(kk, 0))
            continue
        mm = cardinality_max_marginals(pb.cardinality_score[kk - 1], -lam[:, 0], -lam[:, 1])
        total += float(mm.max(axis=1).max())
    return total


def potts_max_marginals(a_i: np.ndarray, a_j: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Max-marginals of ``max_{P_i, P_j} [φ^{pair} + a_i(P_i) + a_j(P_j)]`` (6.15, Algorithm 4).

    Vectorised over edges: ``a_i``, ``a_j`` ``(F, L)`` (``-inf`` = impossible), ``w`` ``(F,)`` the
    score when the labels differ. ``MM_i(l) = a_i(l) + max(a_j(l), w + max_{l' ≠ l} a_j(l'))``,
    the second term from the top two labels of ``a_j``.
    """
    def other_best(a: np.ndarray) -> np.ndarray:
        f, nl = a.shape
        if nl == 1:
            return np.full_like(a, NEG)
        rows = np.arange(f)
        i1 = np.argmax(a, axis=1)
        v1 = a[rows, i1]
        keep = a[rows, i1].copy()
        a[rows, i1] = NEG  # in place on a private copy (below), restored at once
        v2 = a.max(axis=1)
        a[rows, i1] = keep
        return np.where(np.arange(nl)[None, :] == i1[:, None], v2[:, None], v1[:, None])

    w = np.asarray(w, dtype=np.float64)
    if np.all(w <= 0):
        # a penalty (the Potts term of 6.15): for l = argmax a_j, max(a_j(l), w + v2) = v1 and
        # w + v1 <= v1, so MM_i(l) = a_i(l) + max(a_j(l), w + max a_j): no second-best needed
        a_i = np.asarray(a_i, dtype=np.float64)
        a_j = np.asarray(a_j, dtype=np.float64)
        mm_i = np.maximum(a_j, (w + a_j.max(axis=1))[:, None])
        mm_i += a_i
        mm_j = np.maximum(a_i, (w + a_i.max(axis=1))[:, None])
        mm_j += a_j
        return mm_i, mm_j
    a_i = np.array(a_i, dtype=np.float64)
    a_j = np.array(a_j, dtype=np.float64)
    w = w[:, None]
    mm_i = a_i + np.maximum(a_j, w + other_best(a_j))
    mm_j = a_j + np.maximum(a_i, w + other_best(a_i))
    return mm_i, mm_j


def _tree_value(parent: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> float:
    return float(tree_max_marginals(parent, s0, s1)[0].max()) if len(s0) else 0.0


# ----------------------------------------------------------------------------------------------
# MPLP


@dataclass(frozen=True)
class MPLPConfig:
    """Options of :func:`solve_mplp`.

    Attributes
    ----------
    max_passes
        Passes over all blocks (tree, agreement, cardinality, pairwise).
    tolerance
        Stop when the dual decreases by less than this (relative to ``max(1, |dual|)``) over a pass,
        or when the gap closes to this.
    """

    max_passes: int = 50
    tolerance: float = 1e-6
    #: refine the best decoded labelling: pixels re-assigned among its exemplars by
    #: alpha-expansion on 6.11 + 6.15 (the shared expansion code), exemplars fixed
    refine: bool = True
    refine_cycles: int = 5
    #: the dense (N, L) belief tables of the first implementation (the reference; same messages
    #: and dual as the default sparse state, much slower when pruning leaves few labels per pixel)
    dense: bool = False


def edge_colouring(edges: np.ndarray, num_nodes: int) -> list[np.ndarray]:
    """Split edges into matchings (no two edges of a group share a node), greedily."""
    edges = np.asarray(edges, dtype=np.int64)
    colour = np.empty(len(edges), dtype=np.int64)
    used: list[set[int]] = [set() for _ in range(num_nodes)]
    for f, (i, j) in enumerate(edges.tolist()):
        c = 0
        while c in used[i] or c in used[j]:
            c += 1
        colour[f] = c
        used[i].add(c)
        used[j].add(c)
    return [np.flatnonzero(colour == c) for c in range(int(colour.max(initial=-1)) + 1)]


def support_colouring(supports: list[np.ndarray], num_pixels: int) -> list[np.ndarray]:
    """Split the exemplars with a non-empty support into batches of pairwise disjoint supports,
    greedily (first fit) in index order: agreement updates within a batch touch disjoint beliefs,
    so they commute and run as one vectorised update. Each pixel keeps a bit per batch that
    already covers it (64-bit words)."""
    words = np.zeros((num_pixels, 1), dtype=np.uint64)
    colour = np.full(len(supports), -1, dtype=np.int64)
    one = np.uint64(1)
    for mm, sup in enumerate(supports):
        if not sup.size:
            continue
        used = np.bitwise_or.reduce(words[sup], axis=0)
        free = ~used
        w = int(np.flatnonzero(free)[0]) if free.any() else words.shape[1]
        if w == words.shape[1]:
            words = np.concatenate([words, np.zeros((num_pixels, 1), dtype=np.uint64)], axis=1)
            bit = 0
        else:
            f = int(free[w])
            bit = (f & -f).bit_length() - 1
        words[sup, w] |= one << np.uint64(bit)
        colour[mm] = 64 * w + bit
    return [np.flatnonzero(colour == c) for c in range(int(colour.max(initial=-1)) + 1)]


def _segment_first_max(values: np.ndarray, starts: np.ndarray, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per segment of rows and per column: ``(max (S, C), row of its first occurrence (S, C))``."""
    top = np.maximum.reduceat(values, starts, axis=0)
    rows = np.arange(values.shape[0])[:, None]
    big = values.shape[0]
    first = np.minimum.reduceat(np.where(values == top[seg], rows, big), starts, axis=0)
    return top, first


def agreement_max_marginals_batched(e: np.ndarray, gq: np.ndarray, gb: np.ndarray, starts: np.ndarray,
                                    seg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`agreement_max_marginals` of several factors at once: factor ``s`` has ``e[s]``
    ``(K+1,)`` and the rows ``starts[s]..`` of ``gq`` ``(N, K)`` / ``gb`` ``(N,)`` (``seg`` the
    factor of each row; every factor has at least one row)."""
    best = np.maximum(gq, gb[:, None])
    tot = np.add.reduceat(best, starts, axis=0)                      # (S, K) T(c)
    d = gq - gb[:, None]
    top1, first = _segment_first_max(d, starts, seg)
    k = gq.shape[1]
    d2 = d.copy()
    d2[first.ravel(), np.tile(np.arange(k), len(starts))] = NEG
    top2 = np.maximum.reduceat(d2, starts, axis=0)
    v0 = e[:, 0] + np.add.reduceat(gb, starts)
    mm_e = np.empty_like(e)
    mm_e[:, 0] = v0
    mm_e[:, 1:] = e[:, 1:] + tot + np.minimum(0.0, top1)
    rest = (e[:, 1:] + tot)[seg] - best
    mm_q = rest + gq
    rows = np.arange(gq.shape[0])[:, None]
    others_top = np.where(rows == first[seg], top2[seg], top1[seg])
    via_c = rest + gb[:, None] + np.minimum(0.0, others_top)
    mm_b = np.maximum(v0[seg], via_c.max(axis=1))
    return mm_e, mm_q, mm_b


def agreement_values_batched(e: np.ndarray, gq: np.ndarray, gb: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """``(S, K+1)`` the max-marginals of ``E`` alone of :func:`agreement_max_marginals_batched`
    (``v_0`` and ``v_c``: what the dual needs; no top-two, no pixel max-marginals)."""
    best = np.maximum(gq, gb[:, None])
    tot = np.add.reduceat(best, starts, axis=0)
    top1 = np.maximum.reduceat(gq - gb[:, None], starts, axis=0)
    mm_e = np.empty_like(e)
    mm_e[:, 0] = e[:, 0] + np.add.reduceat(gb, starts)
    mm_e[:, 1:] = e[:, 1:] + tot + np.minimum(0.0, top1)
    return mm_e


class _DenseState:
    """Messages and the cached beliefs ``θ̄`` (A.2, A.4) of one MPLP run."""

    def __init__(self, problem: JointExemplarEnergy) -> None:
        self.pb = problem
        m, k1 = problem.exemplar_score.shape
        n, nl = problem.pixel_score.shape
        k = k1 - 1
        self.m, self.k, self.n, self.nl = m, k, n, nl
        lab_of = np.full((m, k1), -1, dtype=np.int64)
        lab_of[problem.label_exemplar[1:], problem.label_class[1:]] = np.arange(1, nl)
        self.lab_of = lab_of
        # feasibility: a pixel label needs its exemplar class; an exemplar class needs a pixel
        ex_ok = np.isfinite(problem.exemplar_score)
        pix = problem.pixel_score.copy()
        lab_ok = np.ones(nl, dtype=bool)
        lab_ok[1:] = ex_ok[problem.label_exemplar[1:], problem.label_class[1:]]
        pix[:, ~lab_ok] = NEG
        allowed_p = np.isfinite(pix)
        has_pix = np.zeros((m, k1), dtype=bool)
        cols = allowed_p[:, 1:].any(axis=0)
        has_pix[problem.label_exemplar[1:][cols], problem.label_class[1:][cols]] = True
        has_pix[:, 0] = True
        exs = np.where(ex_ok & has_pix, problem.exemplar_score, NEG)
        self.theta_e, self.theta_p = exs, pix
        self.allowed_e, self.allowed_p = np.isfinite(exs), allowed_p
        # agreement supports
        self.support = []
        for mm in range(m):
            cols_m = lab_of[mm, 1:]
            valid = cols_m >= 0
            mask = allowed_p[:, cols_m[valid]].any(axis=1) if valid.any() else np.zeros(n, bool)
            self.support.append(np.flatnonzero(mask))
        # messages
        self.lam_tree = np.zeros((m, 2))
        self.lam_agree = np.zeros((m, k1))
        self.delta_agree = [np.zeros((s.size, k + 1)) for s in self.support]  # q_1..q_K, β
        self.card_members = [np.flatnonzero(self.allowed_e[:, kk]) for kk in range(1, k1)]
        self.lam_card = [np.zeros((mem.size, 2)) for mem in self.card_members]
        # δ_{f i}, δ_{f j} of every edge f = (i, j), one contiguous (F, L) table per side
        self.delta_pair = (np.zeros((len(problem.edges), nl)), np.zeros((len(problem.edges), nl)))
        self.matchings = edge_colouring(problem.edges, n)
        self.agree_batches = support_colouring(self.support, n)
        self.pair_allowed = None  # the allowed states of each edge's ends (gathered once, by dual())
        self.levels = None
        self.bE = exs.copy()
        self.bP = pix.copy()

    # ---- blocks
    def update_tree(self) -> None:
        lam = self.lam_tree
        minus0 = self.bE[:, 0] - lam[:, 0]
        minus1 = self.bE[:, 1:].max(axis=1) - lam[:, 1]
        mm = tree_max_marginals(self.pb.parent, minus0, minus1)
        new0 = -minus0 + mm[:, 0] / self.m
        new1 = np.where(np.isfinite(minus1), -minus1 + mm[:, 1] / self.m, 0.0)
        self.bE[:, 0] += new0 - lam[:, 0]
        self.bE[:, 1:] += (new1 - lam[:, 1])[:, None]
        lam[:, 0], lam[:, 1] = new0, new1

    def _agree_inputs(self, mm: int):
        """Inputs of agreement factor ``mm`` and the gathered beliefs of its support (one copy:
        ``bsub`` has ``m``'s columns set to -inf, their values kept in ``own``)."""
        sup = self.support[mm]
        cols = self.lab_of[mm, 1:]
        valid = cols >= 0
        cv = cols[valid]
        old = self.delta_agree[mm]
        gq = np.full((sup.size, self.k), NEG)
        bsub = self.bP[sup]
        own = bsub[:, cv]
        gq[:, valid] = own - old[:, :-1][:, valid]
        bsub[:, cv] = NEG
        gb = bsub.max(axis=1) - old[:, -1]
        return sup, cols, valid, old, gq, gb, bsub, own

    def update_agree(self, mm: int) -> None:
        sup, cols, valid, old, gq, gb, bsub, own = self._agree_inputs(mm)
        lam = self.lam_agree[mm]
        e = self.bE[mm] - lam
        mm_e, mm_q, mm_b = agreement_max_marginals(e, gq, gb)
        size = sup.size + 1
        new_lam = np.where(np.isfinite(e), -e + mm_e / size, 0.0)
        new = np.zeros_like(old)
        new[:, :-1] = np.where(np.isfinite(gq), -gq + mm_q / size, 0.0)
        new[:, -1] = -gb + mm_b / size
        self.bE[mm] += new_lam - lam
        self.lam_agree[mm] = new_lam
        db = new[:, -1] - old[:, -1]
        bsub += db[:, None]            # every other label shifts by the β message's change
        bsub[:, cols[valid]] = own + (new[:, :-1] - old[:, :-1])[:, valid]
        self.bP[sup] = bsub
        self.delta_agree[mm] = new

    def update_card(self, kk: int) -> None:
        mem = self.card_members[kk - 1]
        if mem.size == 0:
            return
        lam = self.lam_card[kk - 1]
        b = self.bE[mem]
        minus1 = b[:, kk] - lam[:, 1]
        others = np.delete(b, kk, axis=1)
        minus0 = others.max(axis=1) - lam[:, 0]
        mm = cardinality_max_marginals(self.pb.cardinality_score[kk - 1], minus0, minus1)
        size = mem.size
        new0 = -minus0 + mm[:, 0] / size
        new1 = -minus1 + mm[:, 1] / size
        d0 = new0 - lam[:, 0]
        upd = b + d0[:, None]
        upd[:, kk] += (new1 - lam[:, 1]) - d0
        self.bE[mem] = upd
        lam[:, 0], lam[:, 1] = new0, new1

    def update_pairs(self, group: np.ndarray) -> None:
        ed = self.pb.edges[group]
        i, j = ed[:, 0], ed[:, 1]
        mi = self.bP[i]
        mi -= self.delta_pair[0][group]
        mj = self.bP[j]
        mj -= self.delta_pair[1][group]
        mm_i, mm_j = potts_max_marginals(mi, mj, self.pb.pair_score[group])
        mm_i *= 0.5
        mm_j *= 0.5
        # new message δ = MM/2 - (b - δ_old), 0 on impossible states; the belief becomes MM/2
        ni = mm_i - mi
        ni[~np.isfinite(mi)] = 0.0
        nj = mm_j - mj
        nj[~np.isfinite(mj)] = 0.0
        self.bP[i] = mm_i
        self.bP[j] = mm_j
        self.delta_pair[0][group] = ni
        self.delta_pair[1][group] = nj

    def one_pass(self) -> None:
        # -inf states (pruned labels) give inf - inf where the message is then set to 0
        with np.errstate(invalid="ignore"):
            self._one_pass()

    def _one_pass(self) -> None:
        self.update_tree()
        for batch in self.agree_batches:  # (the batches' order; within one, updates commute)
            for mm in batch.tolist():
                self.update_agree(mm)
        for kk in range(1, self.k + 1):
            self.update_card(kk)
        for group in self.matchings:
            self.update_pairs(group)

    # ---- the dual 6.16
    def dual(self) -> float:
        total = float(self.bE.max(axis=1).sum()) + float(self.bP.max(axis=1).sum())
        s1 = np.where(self.allowed_e[:, 1:].any(axis=1), -self.lam_tree[:, 1], NEG)
        total += _tree_value(self.pb.parent, -self.lam_tree[:, 0], s1)
        for mm in range(self.m):
            sup = self.support[mm]
            if not sup.size:
                # no pixel can join m: only E_m = 0 is feasible for the factor
                total += float(-self.lam_agree[mm, 0])
                continue
            cols = self.lab_of[mm, 1:]
            valid = cols >= 0
            d = self.delta_agree[mm]
            gq = np.full((sup.size, self.k), NEG)
            ok = self.allowed_p[np.ix_(sup, cols[valid])]
            gq[:, valid] = np.where(ok, -d[:, :-1][:, valid], NEG)
            e = np.where(self.allowed_e[mm], -self.lam_agree[mm], NEG)
            total += agreement_value(e, gq, -d[:, -1])
        total += cardinality_dual(self.pb, self.lam_card, self.k)
        if len(self.pb.edges):
            ed = self.pb.edges
            if self.pair_allowed is None:
                self.pair_allowed = (self.allowed_p[ed[:, 0]], self.allowed_p[ed[:, 1]])
            ai = np.where(self.pair_allowed[0], -self.delta_pair[0], NEG)
            aj = np.where(self.pair_allowed[1], -self.delta_pair[1], NEG)
            mm_i, _ = potts_max_marginals(ai, aj, self.pb.pair_score)
            total += float(mm_i.max(axis=1).sum())
        return total

    # ---- primal decoding
    def decode(self) -> tuple[np.ndarray, np.ndarray]:
        cls = 1 + np.argmax(self.bE[:, 1:], axis=1)
        gain = self.bE[np.arange(self.m), cls] - self.bE[:, 0]
        gain = np.where(np.isfinite(gain), gain, NEG)
        chosen = tree_cut_dp(self.pb.parent, np.where(np.isfinite(gain), gain, -1e300), complete=False).labels
        e = np.where(chosen & np.isfinite(gain), cls, 0)
        p = self._assign(e)
        # drop exemplars no pixel chose (6.13, second case); their pixels cannot exist
        used = np.zeros(self.m, dtype=bool)
        used[self.pb.label_exemplar[p[p > 0]]] = True
        e = np.where(used, e, 0)
        return e, p

    def refine(self, e: np.ndarray, p: np.ndarray, cycles: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixels re-assigned by alpha-expansion among void and the selected ``(m, E_m)`` labels
        (costs ``-φ^{pix}``, Potts weights ``-φ^{pair}``), starting from ``p``; empty exemplars dropped."""
        pb = self.pb
        if np.any(pb.pair_score > 0):
            return e, p  # not a metric: alpha-expansion does not apply
        lex, lcl = pb.label_exemplar, pb.label_class
        ok = np.flatnonzero((np.arange(self.nl) == 0) | ((lex >= 0) & (e[np.maximum(lex, 0)] == lcl) & (lcl > 0)))
        cost = -self.theta_p[:, ok]
        finite = np.isfinite(cost)
        big = 1.0 + np.abs(cost[finite]).sum() + np.abs(pb.pair_score).sum()
        cost = np.where(finite, cost, big)  # never chosen: the start is feasible and moves never rise
        local = np.searchsorted(ok, p)
        res = alpha_expansion(PottsEnergy(cost, pb.edges, -pb.pair_score), init=local, max_cycles=cycles)
        p2 = ok[res.labels]
        used = np.zeros(self.m, dtype=bool)
        used[lex[p2[p2 > 0]]] = True
        return np.where(used, e, 0), p2

    def decode_from_unaries(self) -> tuple[np.ndarray, np.ndarray]:
        """A primal candidate from the potentials alone (no messages): exemplar ``m`` with class
        ``c`` gains ``φ^{ex}_m(c) + Σ_i max(0, φ^{pix}_i(m, c) - φ^{pix}_i(0))``; the incomplete tree
        cut maximising the gains picks the exemplars (exact without pairwise terms when the
        selectable exemplars' pixel supports are disjoint), pixels take their best label among
        void and the selected exemplars, empty exemplars are dropped."""
        pb = self.pb
        gain_l = np.maximum(0.0, np.where(self.allowed_p, self.theta_p - self.theta_p[:, :1], 0.0)).sum(axis=0)
        gain = np.full((self.m, self.k + 1), NEG)
        lex, lcl = pb.label_exemplar[1:], pb.label_class[1:]
        gain[lex, lcl] = gain_l[1:]
        gain = np.where(self.allowed_e, self.theta_e + gain, NEG)
        gain[:, 0] = NEG
        cls = np.argmax(gain, axis=1)
        best = gain[np.arange(self.m), cls]
        chosen = tree_cut_dp(pb.parent, np.where(np.isfinite(best), best, -1e300), complete=False).labels
        e = np.where(chosen & np.isfinite(best) & (best > 0), cls, 0)
        ok = np.zeros(self.nl, dtype=bool)
        ok[0] = True
        ok[1:] = e[lex] == lcl
        p = np.argmax(np.where(ok[None, :] & self.allowed_p, self.theta_p, NEG), axis=1)
        used = np.zeros(self.m, dtype=bool)
        used[pb.label_exemplar[p[p > 0]]] = True
        return np.where(used, e, 0), p

    def _assign(self, e: np.ndarray) -> np.ndarray:
        ok = np.zeros(self.nl, dtype=bool)
        ok[0] = True
        lex, lcl = self.pb.label_exemplar[1:], self.pb.label_class[1:]
        ok[1:] = e[lex] == lcl
        b = np.where(ok[None, :] & self.allowed_p, self.bP, NEG)
        return np.argmax(b, axis=1)


def _segments(starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Concatenated index ranges ``starts[s] .. starts[s] + lengths[s] - 1``."""
    total = int(lengths.sum())
    offs = np.repeat(starts - np.concatenate([[0], np.cumsum(lengths)[:-1]]), lengths)
    return offs + np.arange(total)


def _segment_argmax_first(values: np.ndarray, starts: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Index of the first maximum of each segment (segments ``seg[e]``, beginning at ``starts``)."""
    top = np.maximum.reduceat(values, starts)
    hit = np.flatnonzero(values == top[seg])
    first = np.unique(seg[hit], return_index=True)[1]
    return hit[first]


class _State(_DenseState):
    """:class:`_DenseState` with the pixel beliefs stored sparsely: only the allowed
    (pixel, label) pairs, pixel by pixel (CSR), so every agreement and pairwise update costs the
    number of allowed pairs it touches instead of ``L`` per pixel. The messages, their order and
    the dual are those of the dense state (tested equal); pruning (§6.3) is what makes it fast.

    Pairwise messages live on *slots*: per edge of a matching, one slot per allowed label of
    each end, with the index of the same label's slot at the other end (-1 when that end does not
    allow it: its belief there is ``-inf``).
    """

    def __init__(self, problem: JointExemplarEnergy) -> None:
        super().__init__(problem)
        pb = problem
        pix, lab = np.nonzero(self.allowed_p)                  # row-major: sorted by pixel, then label
        self.ent_pix, self.ent_lab = pix, lab
        self.ent_ex = pb.label_exemplar[lab]                   # -1 for void
        self.ent_cls = pb.label_class[lab] - 1                 # -1 for void
        deg = np.bincount(pix, minlength=self.n)
        self.rowptr = np.concatenate([[0], np.cumsum(deg)])
        self.deg = deg
        self.th = self.theta_p[pix, lab]
        self.b = self.th.copy()
        self.delta_q = np.zeros(pix.size)                      # δ'_{m i}(q_c) on m's own entries
        # the entries of each exemplar, by pixel (its own entries in its support's order)
        self.by_ex = np.lexsort((pix, self.ent_ex))
        ex_sorted = self.ent_ex[self.by_ex]
        self.ex_start = np.searchsorted(ex_sorted, np.arange(self.m))
        self.ex_count = np.searchsorted(ex_sorted, np.arange(self.m), side="right") - self.ex_start
        # during the agreement blocks: beliefs are stored as ``b - B[pixel]`` (the β messages of
        # the batch's exemplars shift every other entry of a row alike), with each row's top two
        # by distinct exemplar (:meth:`_row_tops`)
        self.shift = np.zeros(self.n)
        # per batch of disjoint supports: the gathered index arrays, built once
        self.batch_data = [self._batch(batch) for batch in self.agree_batches]
        # pairwise slots per matching
        self.groups = []
        for group in self.matchings:
            self.groups.append(self._slots(group))
        self.delta_pair = None
        self.bP = None  # dense beliefs unused

    def _batch(self, batch: np.ndarray) -> dict:
        sups = [self.support[mm] for mm in batch.tolist()]
        sizes = np.array([x.size for x in sups])
        sup = np.concatenate(sups)
        seg = np.repeat(np.arange(batch.size), sizes)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        # the batch's own entries, exemplar by exemplar and pixel by pixel: the rows' order
        counts = self.ex_count[batch]
        own = self.by_ex[_segments(self.ex_start[batch], counts)]
        own_seg = np.repeat(np.arange(batch.size), counts)
        pix = self.ent_pix[own]
        new_row = np.ones(own.size, dtype=bool)
        new_row[1:] = (own_seg[1:] != own_seg[:-1]) | (pix[1:] != pix[:-1])
        own_row = np.cumsum(new_row) - 1                                 # every support pixel has one
        own_starts = np.flatnonzero(new_row)
        # the classes each exemplar of the batch can take, as compact columns 0..Kb-1 (after
        # pruning an exemplar keeps a few of the K classes: the blocks work on (rows, Kb), exactly,
        # since a class E_m = c without a label of m has e(c) = -inf and max-marginal -inf)
        allowed = self.allowed_e[batch, 1:]                              # (S, K)
        kb = max(1, int(allowed.sum(axis=1).max(initial=0)))
        rank = np.cumsum(allowed, axis=1) - 1                            # local column of each class
        s_idx, c_idx = np.nonzero(allowed)
        cols = np.zeros((batch.size, kb), dtype=np.int64)                # class (1..K) of each column
        colmask = np.zeros((batch.size, kb), dtype=bool)
        cols[s_idx, rank[s_idx, c_idx]] = c_idx + 1
        colmask[s_idx, rank[s_idx, c_idx]] = True
        own_cls = self.ent_cls[own]
        return {"batch": batch, "sup": sup, "seg": seg, "starts": starts, "own": own, "own_row": own_row,
                "own_starts": own_starts, "own_cls": own_cls, "own_col": rank[seg[own_row], own_cls],
                "cols": cols, "colmask": colmask, "ex_of_row": batch[seg],
                "delta_b": np.zeros(sup.size), "size": (sizes + 1).astype(np.float64)}

    @staticmethod
    def _compact(bd: dict, full: np.ndarray) -> np.ndarray:
        """``(S, Kb+1)`` the columns ``0, cols`` of ``full`` ``(S, K+1)`` (-inf where unused)."""
        out = np.full((full.shape[0], bd["cols"].shape[1] + 1), NEG)
        out[:, 0] = full[:, 0]
        rows = np.arange(full.shape[0])[:, None]
        out[:, 1:] = np.where(bd["colmask"], full[rows, bd["cols"]], NEG)
        return out

    @staticmethod
    def _expand(bd: dict, compact: np.ndarray, k1: int) -> np.ndarray:
        out = np.full((compact.shape[0], k1), NEG)
        out[:, 0] = compact[:, 0]
        m = bd["colmask"]
        out[np.nonzero(m)[0], bd["cols"][m]] = compact[:, 1:][m]
        return out

    def _row_tops(self, rows: np.ndarray | None = None) -> None:
        """Each row's (of ``rows``; None: all) top stored belief ``v1`` with its exemplar ``x1``
        and the top ``v2`` over the entries of other exemplars, with its exemplar ``x2`` (void
        counts as exemplar -1; ``x2 = -2`` when no other exemplar has an entry)."""
        if rows is None:
            rows = np.arange(self.n)
            ent = np.arange(self.b.size)
        else:
            ent = _segments(self.rowptr[rows], self.deg[rows])
        seg = np.repeat(np.arange(rows.size), self.deg[rows])
        starts = np.concatenate([[0], np.cumsum(self.deg[rows])[:-1]])
        vals = self.b[ent]
        first = _segment_argmax_first(vals, starts, seg)
        x1 = self.ent_ex[ent[first]]
        masked = np.where(self.ent_ex[ent] == x1[seg], NEG, vals)
        second = _segment_argmax_first(masked, starts, seg)
        v2 = masked[second]
        self.top_v1[rows], self.top_x1[rows] = vals[first], x1
        self.top_v2[rows] = v2
        self.top_x2[rows] = np.where(np.isfinite(v2), self.ent_ex[ent[second]], -2)

    def update_agree_batch(self, bd: dict) -> None:
        """The agreement updates (A.18, A.19) of one batch of exemplars with disjoint supports.

        ``max_{l ∉ m} b_i(l)`` (the β input of row ``i``) is read from the row's top two by
        distinct exemplar, and the β message shifts the row (``shift``) instead of every entry;
        only the exemplar's own entries are touched, and the tops are updated from them (a row
        is rescanned only when its top exemplar falls below the unknown third)."""
        batch, seg, sup, ex = bd["batch"], bd["seg"], bd["sup"], bd["ex_of_row"]
        old_b = bd["delta_b"]
        x1 = self.top_x1[sup]
        shift = self.shift[sup]
        gb = np.where(x1 != ex, self.top_v1[sup], self.top_v2[sup]) + shift - old_b
        own, own_row, own_col = bd["own"], bd["own_row"], bd["own_col"]
        old_q = self.delta_q[own]
        gq = np.full((seg.size, bd["cols"].shape[1]), NEG)
        gq[own_row, own_col] = self.b[own] + shift[own_row] - old_q
        lam = self.lam_agree[batch]
        e = self.bE[batch] - lam
        mm_e, mm_q, mm_b = agreement_max_marginals_batched(self._compact(bd, e), gq, gb, bd["starts"], seg)
        mm_e = self._expand(bd, mm_e, self.k + 1)
        size = bd["size"]
        new_lam = np.where(np.isfinite(e), -e + mm_e / size[:, None], 0.0)
        g_own = gq[own_row, own_col]
        new_q = np.where(np.isfinite(g_own), -g_own + mm_q[own_row, own_col] / size[seg[own_row]], 0.0)
        new_b = -gb + mm_b / size[seg]
        delta = new_b - old_b
        self.bE[batch] += new_lam - lam
        self.lam_agree[batch] = new_lam
        self.shift[sup] = shift + delta
        self.b[own] += new_q - old_q - delta[own_row]
        self.delta_q[own] = new_q
        bd["delta_b"] = new_b
        # the rows' tops: only the exemplar's own (stored) entries changed
        mv = np.maximum.reduceat(self.b[own], bd["own_starts"])
        v1, v2, x2 = self.top_v1[sup], self.top_v2[sup], self.top_x2[sup]
        was1, was2 = x1 == ex, (x1 != ex) & (x2 == ex)
        up1 = mv >= np.where(was1, v2, v1)              # the exemplar is (or becomes) the top
        nv1, nx1 = np.where(up1, mv, np.where(was1, v2, v1)), np.where(up1, ex, np.where(was1, x2, x1))
        nv2 = np.where(up1, np.where(was1, v2, v1), np.where(was1 | (mv >= v2), mv, v2))
        nx2 = np.where(up1, np.where(was1, x2, x1), np.where(was1 | (mv >= v2), ex, x2))
        self.top_v1[sup], self.top_x1[sup], self.top_v2[sup], self.top_x2[sup] = nv1, nx1, nv2, nx2
        # unknown: the top fell below the second (its new second is the old third), or the
        # second fell below the old second
        rescan = (was1 & ~up1) | (was2 & ~up1 & (mv < v2))
        if rescan.any():
            self._row_tops(sup[rescan])

    def _agreement_phase(self) -> None:
        self.top_v1, self.top_v2 = np.empty(self.n), np.empty(self.n)
        self.top_x1, self.top_x2 = np.empty(self.n, np.int64), np.empty(self.n, np.int64)
        self.shift[:] = 0.0
        self._row_tops()
        for bd in self.batch_data:
            self.update_agree_batch(bd)
        self.b += self.shift[self.ent_pix]
        self.shift[:] = 0.0

    def _slots(self, group: np.ndarray) -> dict:
        ed = self.pb.edges[group]
        out = {"group": group, "w": self.pb.pair_score[group]}
        for side, other in ((0, 1), (1, 0)):
            a, o = ed[:, side], ed[:, other]
            ent = _segments(self.rowptr[a], self.deg[a])
            edge = np.repeat(np.arange(len(group)), self.deg[a])
            # slot of the same label at the other end: search the other end's (sorted) labels
            oent = _segments(self.rowptr[o], self.deg[o])
            key_self = edge.astype(np.int64) * self.nl + self.ent_lab[ent]
            oedge = np.repeat(np.arange(len(group)), self.deg[o])
            key_other = oedge.astype(np.int64) * self.nl + self.ent_lab[oent]
            pos = np.searchsorted(key_other, key_self)
            pos_c = np.minimum(pos, key_other.size - 1)
            match = np.where(key_other[pos_c] == key_self, pos_c, -1)
            starts = np.concatenate([[0], np.cumsum(self.deg[a])[:-1]])
            out[side] = {"ent": ent, "edge": edge, "match": match, "starts": starts,
                         "delta": np.zeros(ent.size)}
        return out

    # ---- blocks
    def update_pairs(self, gi: int) -> None:
        g = self.groups[gi]
        si, sj = g[0], g[1]
        a_i = self.b[si["ent"]] - si["delta"]
        a_j = self.b[sj["ent"]] - sj["delta"]
        mm_i = self._potts_side(a_i, si, a_j, sj, g["w"])
        mm_j = self._potts_side(a_j, sj, a_i, si, g["w"])
        mm_i *= 0.5
        mm_j *= 0.5
        si["delta"] = mm_i - a_i
        sj["delta"] = mm_j - a_j
        self.b[si["ent"]] = mm_i
        self.b[sj["ent"]] = mm_j

    @staticmethod
    def _potts_side(a_s, side, a_o, other, w) -> np.ndarray:
        """``MM_s(l) = a_s(l) + max(a_o(l), w + max_{l' ≠ l} a_o(l'))`` on one end's slots (A.21,
        Algorithm 4); ``a_o(l) = -inf`` where the other end has no slot for ``l``."""
        top1 = np.maximum.reduceat(a_o, other["starts"])
        same = np.where(side["match"] >= 0, a_o[np.maximum(side["match"], 0)], NEG)
        e = side["edge"]
        if np.all(w <= 0):
            return a_s + np.maximum(same, w[e] + top1[e])
        arg = _segment_argmax_first(a_o, other["starts"], other["edge"])
        masked = a_o.copy()
        masked[arg] = NEG
        top2 = np.maximum.reduceat(masked, other["starts"])
        is_top = side["match"] == arg[e]
        best_other = np.where(is_top, top2[e], top1[e])
        return a_s + np.maximum(same, w[e] + best_other)

    def _one_pass(self) -> None:
        self.update_tree()
        self._agreement_phase()
        for kk in range(1, self.k + 1):
            self.update_card(kk)
        for gi in range(len(self.groups)):
            self.update_pairs(gi)

    # ---- the dual 6.16
    def dual(self) -> float:
        total = float(self.bE.max(axis=1).sum()) + float(np.maximum.reduceat(self.b, self.rowptr[:-1]).sum())
        s1 = np.where(self.allowed_e[:, 1:].any(axis=1), -self.lam_tree[:, 1], NEG)
        total += _tree_value(self.pb.parent, -self.lam_tree[:, 0], s1)
        empty = np.array([not x.size for x in self.support], dtype=bool)
        total += float(-self.lam_agree[empty, 0].sum())   # no pixel can join: only E_m = 0
        for bd in self.batch_data:
            batch = bd["batch"]
            gq = np.full((bd["seg"].size, bd["cols"].shape[1]), NEG)
            gq[bd["own_row"], bd["own_col"]] = -self.delta_q[bd["own"]]
            e = np.where(self.allowed_e[batch], -self.lam_agree[batch], NEG)
            mm_e = agreement_values_batched(self._compact(bd, e), gq, -bd["delta_b"], bd["starts"])
            total += float(mm_e.max(axis=1).sum())
        total += cardinality_dual(self.pb, self.lam_card, self.k)
        for g in self.groups:
            mm_i = self._potts_side(-g[0]["delta"], g[0], -g[1]["delta"], g[1], g["w"])
            total += float(np.maximum.reduceat(mm_i, g[0]["starts"]).sum())
        return total

    # ---- primal decoding
    def _assign(self, e: np.ndarray) -> np.ndarray:
        ok = (self.ent_lab == 0) | (e[np.maximum(self.ent_ex, 0)] == self.ent_cls + 1)
        vals = np.where(ok, self.b, NEG)
        first = _segment_argmax_first(vals, self.rowptr[:-1], self.ent_pix)
        return self.ent_lab[first]


def solve_mplp(problem: JointExemplarEnergy, config: MPLPConfig = MPLPConfig()) -> SolveResult:
    """MPLP on the dual 6.16 (module docstring) with a decoded labelling after every pass.

    Returns
    -------
    SolveResult
        ``labels``: ``(N,)`` pixel labels of the best decoded labelling; ``info["exemplar_labels"]``
        its ``(M,)`` exemplar classes (the best of the per-pass decodings and the unary candidate,
        then refined); ``energy = -score`` of that labelling (direct evaluation);
        ``bound = -dual`` (a lower bound on the minimum energy); ``trace``: the dual (thesis
        orientation, non-increasing) before the first and after every pass;
        ``info["primal_trace"]``: the decoded score per pass; ``info["decoded_score"]`` the best
        of them, before the alpha-expansion refinement (:class:`MPLPConfig`); ``info["gap"]``
        ``dual - score``.
        Status ``"optimal"`` when the gap closed, ``"converged"`` when the dual stalled.
    """
    t0 = time.perf_counter()
    st = (_DenseState if config.dense else _State)(problem)
    duals = [st.dual()]
    primal_trace = []
    e0, p0 = st.decode_from_unaries()
    best_score, best = problem.score(e0, p0), (e0, p0)
    status = "iteration_limit"
    passes = 0
    for _ in range(config.max_passes):
        passes += 1
        st.one_pass()
        duals.append(st.dual())
        e, p = st.decode()
        s = problem.score(e, p)
        primal_trace.append(s)
        if s > best_score:
            best_score, best = s, (e, p)
        scale = max(1.0, abs(duals[-1]))
        if duals[-1] - best_score <= config.tolerance * scale:
            status = "optimal"
            break
        if duals[-2] - duals[-1] <= config.tolerance * scale:
            status = "converged"
            break
    e, p = best
    decoded_score = best_score
    if config.refine and status != "optimal":
        e2, p2 = st.refine(e, p, config.refine_cycles)
        s2 = problem.score(e2, p2)
        if s2 > best_score:
            best_score, e, p = s2, e2, p2
    dual = min(duals)
    return SolveResult(
        labels=p, energy=-best_score, bound=-dual, status=status, iterations=passes,
        seconds=time.perf_counter() - t0, trace=tuple(duals),
        info={"solver": "mplp", "exemplar_labels": e, "primal_trace": tuple(primal_trace),
              "dual": dual, "score": best_score, "gap": dual - best_score,
              "decoded_score": decoded_score},
    )
