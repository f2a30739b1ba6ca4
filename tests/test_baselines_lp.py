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


def brute_force(problem: SupportProblem, weights: EnergyWeights) -> float:
    """min energy over every integral (S, T, M) labelling."""
    n = problem.n_regions
    coef = coefficients(problem, weights)
    best = np.inf
    for classes in itertools.product(range(1, 5), repeat=n):
        for options in itertools.product(range(2 * n + 3), repeat=n):
            best = min(best, energy(Labelling(np.array(options), np.array(classes)), coef))
    return best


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


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 2), st.integers(0, 100_000), st.sampled_from([0.2, 1.0]))
def test_lp_bounds_the_integer_optimum_and_is_exact_when_tight(n, seed, concentration):
    rng = np.random.default_rng(seed)
    problem = random_problem(rng, n, concentration)
    weights = EnergyWeights()
    result = infer(problem, weights)
    check_hard_constraints(result.labelling, n)
    best = brute_force(problem, weights)
    rounded = energy(result.labelling, coefficients(problem, weights))
    assert result.objective <= best + 1e-6          # a relaxation never costs more
    assert rounded >= best - 1e-6                   # the rounding is a feasible labelling
    if result.tight:
        assert rounded == pytest.approx(best, abs=1e-6)


@settings(max_examples=15, deadline=None)
@given(st.integers(3, 25), st.integers(0, 100_000))
def test_rounded_lp_output_always_satisfies_the_hard_constraints(n, seed):
    result = infer(random_problem(np.random.default_rng(seed), n, 0.3))
    check_hard_constraints(result.labelling, n)
    assert 0.0 <= result.max_fractionality <= 0.5 + 1e-9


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
    result = infer(obvious_problem())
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
    no_ggc = infer(problem, EnergyWeights(global_ground=0.0))
    with_ggc = infer(problem, EnergyWeights(global_ground=1.0))
    assert no_ggc.labelling.structure[4] == GROUND
    assert with_ggc.labelling.structure[4] != GROUND
    check_hard_constraints(with_ggc.labelling, 5)


def test_empty_frame():
    empty = SupportProblem(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0), np.zeros(0), np.zeros((0, 0)),
                           np.zeros((2, 4, 4)))
    result = infer(empty)
    assert result.labelling.option.size == 0 and result.tight
