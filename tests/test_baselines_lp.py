"""The support LP (thesis 7.2.2): hard constraints, agreement with brute-force IP minimisation."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nyud.baselines.support import FURNITURE, GROUND, PROP, STRUCTURE
from nyud.baselines.support.energy import (
    EnergyWeights,
    Labelling,
    SupportProblem,
    build_lp,
    coefficients,
    decode_option,
    encode_option,
    energy,
    infer,
)


def random_problem(rng: np.random.Generator, n: int, concentration: float = 0.5) -> SupportProblem:
    bottom = rng.uniform(0, 1.5, n)
    return SupportProblem(
        support_prob=rng.dirichlet(np.full(2 * n + 3, concentration), size=n),
        structure_prob=rng.dirichlet(np.full(4, concentration), size=n),
        bottom=bottom, top=bottom + rng.uniform(0, 1, n),
        horizontal_gap=rng.uniform(0, 2, (n, n)),
        transition=rng.uniform(0, 3, (2, 4, 4)),
    )


def equation_energy(problem: SupportProblem, w: EnergyWeights, support: list[tuple[int, int]],
                    classes: list[int]) -> float:
    """E(S, T, M) of eqs. 7.3-7.8 with the reference's weights, evaluated term by term.

    ``support[i] = (S_i, T_i)``: ``S_i`` in 1..R (a visible region), ``"h"`` (hidden) or ``"g"``
    (ground), ``T_i`` 0 (below) / 1 (behind); ``classes[i] = M_i`` in 1..4. Written from the
    thesis's text (option order of section 7.2.2: below by 1..R, h; behind by 1..R, h; ground),
    not from the module's coefficients.
    """
    n = problem.n_regions
    hb, ht, gap = problem.bottom, problem.top, problem.horizontal_gap
    total = 0.0
    for i, ((s, t), m) in enumerate(zip(support, classes)):
        # 7.7 (hard): S_i = g  <=>  M_i = ground; nobody supports itself
        if (s == "g") != (m == GROUND) or s == i + 1:
            return float("inf")
        if s == "g":
            column = 2 * (n + 1)
        elif s == "h":
            column = n if t == 0 else 2 * n + 1
        else:
            column = (s - 1) if t == 0 else n + 1 + (s - 1)
        # 7.3: the local classifiers (alpha, beta); "below by h" costs rho2 / R instead
        if s == "h" and t == 0 and w.hidden_below is not None:
            total += w.support_data * w.hidden_below / n
        else:
            total += w.support_data * -np.log(max(problem.support_prob[i, column], 1e-9))
        total += w.structure_data * -np.log(max(problem.structure_prob[i, m - 1], 1e-9))
        if s == "g":
            continue
        # 7.5: structure-class transition (the hidden region is ground)
        m_sup = GROUND if s == "h" else classes[s - 1]
        total += w.transition * problem.transition[t, m - 1, m_sup - 1]
        # 7.6: support consistency (the hidden floor is at height 0, V = 0)
        if t == 0:
            top = 0.0 if s == "h" else ht[s - 1]
            total += w.vertical * (hb[i] - top) ** 2
        elif s != "h":
            outside = hb[i] < hb[s - 1] or ht[i] > ht[s - 1]
            total += w.horizontal * (gap[i, s - 1] ** 2 + w.behind_extent_penalty * outside)
    # 7.8: global ground consistency, the reference's form
    for i, m in enumerate(classes):
        if m == GROUND and hb[i] > min(hb) + w.ground_margin:
            total += w.global_ground
    if w.hidden_floor_exclusive:
        hidden = [s == "h" for s, _ in support]
        if GROUND in classes and any(hidden):
            return float("inf")
        if GROUND not in classes and not any(s == "h" and t == 0 for s, t in support):
            return float("inf")
    return float(total)


def every_labelling(n: int):
    options = [(j, t) for t in (0, 1) for j in [*range(1, n + 1), "h"]] + [("g", 0)]
    for support in itertools.product(options, repeat=n):
        for classes in itertools.product(range(1, 5), repeat=n):
            yield list(support), list(classes)


def brute_force(problem: SupportProblem, weights: EnergyWeights) -> float:
    """min of :func:`equation_energy` over every integral (S, T, M) labelling."""
    return min(equation_energy(problem, weights, s, m) for s, m in every_labelling(problem.n_regions))


def as_equation_labelling(lab: Labelling) -> tuple[list[tuple], list[int]]:
    out = []
    for supporter, kind in lab.support_rows():
        out.append(("g", 0) if supporter == 0 else ("h" if supporter == -1 else supporter, kind - 1))
    return out, [int(c) for c in lab.structure]


def check_hard_constraints(lab: Labelling, n: int) -> None:
    assert lab.option.shape == (n,) and lab.structure.shape == (n,)
    for i in range(n):
        supporter, kind = decode_option(int(lab.option[i]), n)
        assert lab.structure[i] in (1, 2, 3, 4)
        # ground consistency (7.7 / 7.12): S_i = g  <=>  M_i = ground
        assert (supporter == 0) == (lab.structure[i] == GROUND)
        assert supporter != i + 1                       # nobody supports itself
        assert -1 <= supporter <= n
        assert kind in ((0,) if supporter == 0 else (1, 2))


def test_option_encoding_round_trips():
    n = 4
    seen = set()
    for k in range(2 * n + 3):
        s, t = decode_option(k, n)
        assert encode_option(s, t, n) == k
        seen.add((s, t))
    assert (0, 0) in seen and (-1, 1) in seen and (-1, 2) in seen and (4, 2) in seen


def test_lp_solution_satisfies_every_lp_constraint():
    rng = np.random.default_rng(5)
    problem = random_problem(rng, 8)
    lp = build_lp(coefficients(problem, EnergyWeights()))
    result = infer(problem)
    ax = lp.a @ result.x
    assert (ax >= lp.lo - 1e-7).all() and (ax <= lp.hi + 1e-7).all()
    assert (result.x >= -1e-9).all() and (result.x <= lp.ub + 1e-9).all()
    assert result.objective == pytest.approx(float(lp.c @ result.x), abs=1e-6)
    check_hard_constraints(result.labelling, 8)


WEIGHTS = [EnergyWeights(), EnergyWeights(hidden_floor_exclusive=False, hidden_below=None),
           EnergyWeights(support_data=1, structure_data=1, global_ground=1, transition=1, horizontal=1)]


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 2), st.integers(0, 100_000), st.sampled_from([0.2, 1.0]), st.integers(0, 2))
def test_lp_objective_is_the_equations_energy(n, seed, concentration, which):
    """The LP bounds the integer optimum of eqs. 7.3-7.8 (evaluated independently, by brute
    force), equals it when tight, and the module's energy of any labelling is the equations'."""
    rng = np.random.default_rng(seed)
    problem = random_problem(rng, n, concentration)
    weights = WEIGHTS[which]
    result = infer(problem, weights)
    check_hard_constraints(result.labelling, n)
    best = brute_force(problem, weights)
    rounded = equation_energy(problem, weights, *as_equation_labelling(result.labelling))
    assert result.objective <= best + 1e-6          # a relaxation never costs more
    if np.isfinite(rounded):
        assert rounded >= best - 1e-6
    if result.tight:
        assert result.objective == pytest.approx(best, abs=1e-6)
        assert rounded == pytest.approx(best, abs=1e-6)
    coef = coefficients(problem, weights)
    for _ in range(20):
        lab = Labelling(rng.integers(0, 2 * n + 3, n), rng.integers(1, 5, n))
        assert energy(lab, coef) == pytest.approx(
            equation_energy(problem, weights, *as_equation_labelling(lab)), abs=1e-9)


def test_a_frustrated_cycle_makes_the_lp_fractional():
    """Three regions that must support each other in a cycle, each furniture or prop, with
    transitions that forbid equal classes: every integral labelling pays one forbidden
    transition (an odd cycle cannot alternate), while the relaxation puts half of each region
    on each class and pays nothing. The LP must be fractional, strictly below the integer
    optimum, and its rounding still a valid labelling."""
    n = 3
    sp = np.full((n, 2 * n + 3), 1e-6)
    for i, j in ((1, 2), (2, 3), (3, 1)):
        sp[i - 1, encode_option(j, 1, n)] = 1.0
    sp /= sp.sum(axis=1, keepdims=True)
    sm = np.full((n, 4), 1e-6)
    sm[:, [FURNITURE - 1, PROP - 1]] = 0.5
    sm /= sm.sum(axis=1, keepdims=True)
    transition = np.zeros((2, 4, 4))
    transition[:, FURNITURE - 1, FURNITURE - 1] = transition[:, PROP - 1, PROP - 1] = 10.0
    zeros = np.zeros(n)
    problem = SupportProblem(sp, sm, zeros, zeros, np.zeros((n, n)), transition)
    weights = EnergyWeights(hidden_floor_exclusive=False, hidden_below=None)
    result = infer(problem, weights)
    assert not result.tight
    assert result.max_fractionality == pytest.approx(0.5, abs=1e-6)
    best = brute_force(problem, weights)
    # one forbidden transition (lambda * 10) on top of the shared local costs
    local = 3 * (weights.support_data * -np.log(sp[0, encode_option(2, 1, n)])
                 + weights.structure_data * -np.log(sm[0, FURNITURE - 1]))
    assert best == pytest.approx(local + weights.transition * 10.0, abs=1e-6)
    assert result.objective == pytest.approx(local, abs=1e-6)
    check_hard_constraints(result.labelling, n)
    rounded = equation_energy(problem, weights, *as_equation_labelling(result.labelling))
    assert rounded >= best - 1e-9


def obvious_problem() -> SupportProblem:
    """floor(1), wall(2), table(3), cup(4), picture(5) with near-certain local evidence."""
    n = 5
    eps = 1e-3
    sp = np.full((n, 2 * n + 3), eps)

    def put(i, supporter, kind, p):
        sp[i - 1, encode_option(supporter, kind, n)] = p

    put(1, 0, 0, 0.9)
    put(2, 1, 1, 0.6)
    put(3, 1, 1, 0.6)
    put(4, 3, 1, 0.5)
    put(4, 2, 2, 0.45)       # the classifier is almost torn for the cup ...
    put(5, 2, 2, 0.7)
    sm = np.array([[0.9, 0.04, 0.03, 0.03], [0.05, 0.85, 0.05, 0.05], [0.05, 0.1, 0.8, 0.05],
                   [0.05, 0.05, 0.2, 0.7], [0.02, 0.1, 0.08, 0.8]])
    bottom = np.array([0.0, 0.0, 0.0, 0.75, 1.2])
    top = np.array([0.0, 2.5, 0.75, 0.87, 1.8])
    gap = np.zeros((n, n))
    transition = np.full((2, 4, 4), 3.0)
    transition[0, PROP - 1, FURNITURE - 1] = 0.1      # ... but props stand on furniture
    transition[1, PROP - 1, STRUCTURE - 1] = 0.1      # and hang on walls
    transition[0, FURNITURE - 1, GROUND - 1] = 0.1
    transition[0, STRUCTURE - 1, GROUND - 1] = 0.1
    return SupportProblem(sp / sp.sum(axis=1, keepdims=True), sm, bottom, top, gap, transition)


def test_lp_on_the_obvious_cup_table_scene():
    result = infer(obvious_problem(), EnergyWeights(hidden_below=None))
    assert result.tight
    rows = result.labelling.support_rows()
    assert rows == [(0, 0), (1, 1), (1, 1), (3, 1), (2, 2)]
    assert result.labelling.structure.tolist() == [GROUND, STRUCTURE, FURNITURE, PROP, PROP]


def test_global_ground_consistency_moves_the_floor_label_down():
    problem = obvious_problem()
    # the classifier now prefers "ground" for the picture, high on the wall
    problem.structure_prob[4] = [0.7, 0.1, 0.1, 0.1]
    problem.support_prob[4, encode_option(0, 0, 5)] = 0.5
    problem.support_prob[4] /= problem.support_prob[4].sum()
    plain = dict(support_data=1.0, structure_data=1.0, hidden_below=None)
    no_ggc = infer(problem, EnergyWeights(global_ground=0.0, **plain))
    with_ggc = infer(problem, EnergyWeights(global_ground=5.0, **plain))
    assert no_ggc.labelling.structure[4] == GROUND
    assert with_ggc.labelling.structure[4] != GROUND
    check_hard_constraints(with_ggc.labelling, 5)


def test_empty_frame():
    empty = SupportProblem(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0), np.zeros(0), np.zeros((0, 0)),
                           np.zeros((2, 4, 4)))
    result = infer(empty)
    assert result.labelling.option.size == 0 and result.tight


def test_a_region_without_depth_is_not_a_free_supporter():
    """floor(1), table(2), cup(3) and a region without depth(4). D_s slightly prefers the
    depthless region as the cup's supporter; its unknown height gap must cost an average gap
    (not 0), so the table, whose top meets the cup's bottom, wins."""
    n = 4
    sp = np.full((n, 2 * n + 3), 1e-4)
    sp[0, encode_option(0, 0, n)] = 1.0
    sp[1, encode_option(1, 1, n)] = 1.0
    sp[3, encode_option(1, 1, n)] = 1.0
    sp[2, encode_option(2, 1, n)] = 0.48
    sp[2, encode_option(4, 1, n)] = 0.52
    sp /= sp.sum(axis=1, keepdims=True)
    sm = np.array([[0.9, 0.03, 0.04, 0.03], [0.03, 0.04, 0.9, 0.03], [0.03, 0.03, 0.04, 0.9],
                   [0.03, 0.03, 0.9, 0.04]])
    bottom = np.array([0.0, 0.0, 0.75, np.nan])
    top = np.array([0.0, 0.75, 0.87, np.nan])
    transition = np.ones((2, 4, 4))
    problem = SupportProblem(sp, sm, bottom, top, np.nan_to_num(np.zeros((n, n))), transition)
    weights = EnergyWeights(hidden_below=None)
    coef = coefficients(problem, weights)
    assert np.isfinite(coef.theta_s).all() and np.isfinite(coef.theta_m).all()
    result = infer(problem, weights)
    assert result.labelling.support_rows()[2] == (2, 1)
    # the depthless option's consistency cost is the mean of the known pairs' (7.6) costs
    known = [(bottom[i] - top[j]) ** 2 for i in range(3) for j in range(3) if i != j]
    assert coef.theta_s[2, encode_option(4, 1, n)] == pytest.approx(
        weights.support_data * -np.log(sp[2, encode_option(4, 1, n)]) + weights.vertical * np.mean(known))


@settings(max_examples=10, deadline=None)
@given(st.integers(2, 12), st.integers(0, 100_000), st.booleans())
def test_dropping_dominated_options_keeps_the_lp_optimum(n, seed, exclusive):
    from nyud.baselines.support.energy import solve_lp

    problem = random_problem(np.random.default_rng(seed), n, 0.3)
    coef = coefficients(problem, EnergyWeights(hidden_floor_exclusive=exclusive))
    full, pruned = build_lp(coef, prune=False), build_lp(coef, prune=True)
    assert pruned.keep is not None and pruned.keep.size < full.c.size
    x_full, obj_full = solve_lp(full)
    x_pruned, obj_pruned = solve_lp(pruned)
    assert obj_pruned == pytest.approx(obj_full, abs=1e-6)
    ax = full.a @ x_pruned                         # the pruned optimum is feasible in the full LP
    assert (ax >= full.lo - 1e-7).all() and (ax <= full.hi + 1e-7).all()


def test_rounding_satisfies_the_hidden_floor_constraints():
    """Rounding a fractional LP optimum (most likely class and support) can break the
    hidden-floor constraints; the repaired labelling never does, and on two regions it is never
    better than the brute-force integer optimum (so it is a real labelling of eqs. 7.3-7.8)."""
    from nyud.baselines.support.energy import build_lp, round_solution, solve_lp

    weights = EnergyWeights()
    broken = 0
    for seed in range(260):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(2, 9))
        problem = random_problem(rng, n, float(rng.choice([0.2, 0.5, 1.0])))
        coef = coefficients(problem, weights)
        result = infer(problem, weights)
        check_hard_constraints(result.labelling, n)
        repaired = equation_energy(problem, weights, *as_equation_labelling(result.labelling))
        assert np.isfinite(repaired) and repaired == pytest.approx(energy(result.labelling, coef))
        naive = round_solution(build_lp(coef), solve_lp(build_lp(coef))[0])
        if not np.isfinite(energy(naive, coef)):
            broken += 1
            assert result.repaired >= 1 and not result.tight
            if n == 2:
                assert repaired >= brute_force(problem, weights) - 1e-9
        elif result.tight:
            assert result.repaired == 0
    assert broken >= 3               # the naive rounding does break them on these problems
