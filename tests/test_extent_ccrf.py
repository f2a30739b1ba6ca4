"""The CCRF (thesis eqs. 8.6-8.10) against brute force, and against an Ising MRF."""

from __future__ import annotations

from itertools import product

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nyud.baselines.extent.edge_groups import (
    EdgeGroupConfig,
    build_edge_groups,
    detect_lines,
    line_group,
)
from nyud.baselines.inference.ccrf import CCRFProblem, psi_pairwise, solve_ccrf, solve_ising
from nyud.baselines.inference.grid import (
    HARD,
    binary_energy,
    grid_edges,
    minimise_binary,
)


def all_labellings(shape):
    n = shape[0] * shape[1]
    for bits in product((0, 1), repeat=n):
        yield np.array(bits, dtype=bool).reshape(shape)


# ------------------------------------------------------------------ grid min cut
@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_minimise_binary_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    shape = (2, 3)
    edges = grid_edges(shape, connectivity=8 if seed % 2 else 4)
    cost0, cost1 = rng.uniform(0, 3, shape), rng.uniform(0, 3, shape)
    weights = rng.uniform(0, 2, edges.count)
    got = minimise_binary(cost0, cost1, edges, weights)
    best = min(binary_energy(cost0, cost1, edges, weights, x) for x in all_labellings(shape))
    assert binary_energy(cost0, cost1, edges, weights, got) == pytest.approx(best, abs=1e-9)


def test_grid_edges_order_and_counts():
    edges = grid_edges((3, 4), connectivity=8)
    assert edges.count == 3 * 3 + 2 * 4 + 2 * (2 * 3)
    assert np.all(edges.i < edges.j)
    assert list(edges.kind[:9]) == [0] * 9  # horizontal edges come first


# ------------------------------------------------------------------ eq. 8.9 == eq. 8.7
@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 1), st.integers(0, 1)), min_size=1, max_size=5),
       st.floats(0.1, 3.0), st.floats(0.1, 5.0))
def test_eq_8_9_minimised_over_auxiliaries_is_eq_8_7(pairs, slope, cap):
    xi = np.array([a for a, _ in pairs])
    xj = np.array([b for _, b in pairs])
    t = int((xi != xj).sum())
    # brute force over h and every z vector, with T = theta and theta_ij = lambda
    best = min(psi_pairwise(xi, xj, h, np.array(z), theta_ij=slope, T=cap)
               for h in (0, 1) for z in product((0, 1), repeat=len(pairs)))
    assert best == pytest.approx(min(slope * t, cap))


# ------------------------------------------------------------------ eq. 8.10 vs eq. 8.8
def tiny_problem(seed: int, *, slope=1.0, cap=2.5, ising=1.0, hierarchy="printed") -> CCRFProblem:
    rng = np.random.default_rng(seed)
    shape = (3, 3)
    observed = rng.choice([-1, -1, 0, 1], size=shape)
    edges = grid_edges(shape, connectivity=4)
    groups = tuple(rng.choice(edges.count, size=rng.integers(2, 5), replace=False) for _ in range(3))
    hierarchies = ((0, 1), (2,)) if seed % 2 else ((0,), (1,), (2,))
    return CCRFProblem(observed, groups, hierarchies, slope=slope, cap=cap, ising=ising, bias=0.01,
                       hierarchy=hierarchy)


def min_over_auxiliaries(problem: CCRFProblem, x: np.ndarray) -> float:
    options = [range(-1, len(h)) for h in problem.hierarchies]
    best = np.inf
    for choice in product(*options):
        active = np.zeros(len(problem.groups), bool)
        for members, pick in zip(problem.hierarchies, choice):
            if pick >= 0:
                active[members[pick]] = True
        best = min(best, problem.energy_constrained(x, active))
    return best


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_eq_8_10_equals_eq_8_8_up_to_a_constant(seed):
    problem = tiny_problem(seed, hierarchy="printed")
    constant = sum((len(h) - 1) * problem.cap for h in problem.hierarchies)
    for x in all_labellings(problem.shape):
        e88 = problem.energy(x)
        if np.isfinite(e88):
            assert min_over_auxiliaries(problem, x) == pytest.approx(e88 + constant)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_exclusive_reading_pairwise_form_equals_its_energy(seed):
    problem = tiny_problem(seed, hierarchy="exclusive")
    for x in all_labellings(problem.shape):
        e = problem.energy(x)
        if np.isfinite(e):
            assert min_over_auxiliaries(problem, x) == pytest.approx(e)
            # direct: a hierarchy pays lambda * sum t, less the best single group's saving
            t = problem.cut_counts(x)
            direct = problem._unary_and_ising(x)
            for members in problem.hierarchies:
                tk = [problem.slope * t[k] for k in members]
                options = [sum(tk)] + [problem.cap + sum(tk) - tk[k] for k in range(len(tk))]
                direct += min(options)
            assert e == pytest.approx(direct)


def test_eq_8_10_and_8_8_differ_when_children_have_different_caps():
    """The equivalence needs one theta per hierarchy: with two caps the minimisers can differ.

    Hierarchy {A, B}; eq. 8.8 charges min(F_A, F_B), eq. 8.10 charges F_active + T_other. With
    caps 1 (A) and 5 (B) and neither cut, eq. 8.8 gives 0 while eq. 8.10's best (A active)
    pays T_B = 5 and (B active) pays T_A = 1: the constant depends on the choice.
    """
    caps = {"A": 1.0, "B": 5.0}
    slope = 1.0
    t = {"A": 0, "B": 3}
    e88 = min(min(slope * t[k], caps[k]) for k in caps)
    e810 = min(slope * t["A"] + caps["B"], slope * t["B"] + caps["A"], caps["A"] + caps["B"])
    assert e88 == 0.0 and e810 == 4.0  # B active: 3 + T_A = 4 ; A active: 0 + 5
    t2 = {"A": 3, "B": 0}
    e88_2 = min(min(slope * t2[k], caps[k]) for k in caps)
    e810_2 = min(slope * t2["A"] + caps["B"], slope * t2["B"] + caps["A"], caps["A"] + caps["B"])
    # eq. 8.8 ranks the two labellings equal (0 and 0); eq. 8.10 does not (4 and 1)
    assert e88_2 == e88 and e810_2 != e810


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10_000))
def test_solver_reaches_the_brute_force_minimum(seed):
    problem = tiny_problem(seed, hierarchy="exclusive" if seed % 3 else "printed")
    result = solve_ccrf(problem)
    assert result.status == "optimal"
    best = min(problem.energy(x) for x in all_labellings(problem.shape))
    assert result.energy == pytest.approx(best, abs=1e-9)
    assert problem.energy(result.labels) == pytest.approx(result.energy)


def test_local_search_never_rises_and_respects_observations():
    problem = tiny_problem(7, hierarchy="exclusive")
    result = solve_ccrf(problem, max_configurations=1)
    assert result.status == "converged"
    optimum = solve_ccrf(problem).energy
    assert result.energy >= optimum - 1e-9
    assert np.isfinite(result.energy)
    y = problem.observed
    assert np.all(result.labels[y == 1]) and not np.any(result.labels[y == 0])


def test_no_groups_is_the_ising_mrf():
    rng = np.random.default_rng(3)
    observed = rng.choice([-1, 0, 1], size=(6, 7))
    problem = CCRFProblem(observed, ising=1.0)
    ising = solve_ising(observed, weight=1.0)
    result = solve_ccrf(problem)
    assert result.energy == pytest.approx(problem.energy(ising))


# ------------------------------------------------------------------ CCRF beats Ising
def square_missing_corner(size=40, side=24, hidden=10):
    """A square seen with its lower-right corner hidden by an unknown block."""
    y = np.zeros((size, size), np.int8)
    top = (size - side) // 2
    y[top:top + side, top:top + side] = 1
    bottom = top + side
    y[bottom - hidden:bottom + 4, bottom - hidden:bottom + 4] = -1
    truth = np.zeros((size, size), bool)
    truth[top:top + side, top:top + side] = True
    return y, truth


def corner_problem(hierarchy: str, hallucinate: bool):
    observed, truth = square_missing_corner()
    groups = build_edge_groups(observed, EdgeGroupConfig(), parabolas=False, hallucinate=hallucinate)
    problem = CCRFProblem(observed, groups.groups, groups.hierarchies, slope=1.0, cap=3.0,
                          ising=1.0, bias=1e-6, hierarchy=hierarchy)
    return observed, truth, groups, problem


@pytest.mark.parametrize("hallucinate", [False, True])
def test_ccrf_completes_the_corner_that_an_ising_mrf_cuts(hallucinate):
    observed, truth, groups, problem = corner_problem("exclusive", hallucinate)
    assert len(groups.lines) >= 4  # the square's four sides
    ccrf = solve_ccrf(problem)
    hidden = observed == -1
    ising8 = solve_ising(observed, weight=1.0, connectivity=8)
    ising8_errors = int((ising8 != truth)[hidden].sum())
    ccrf_errors = int((ccrf.labels != truth)[hidden].sum())
    assert ising8_errors > 10  # the Euclidean-ish MRF cuts the corner off diagonally
    assert ccrf_errors == 0    # the two sides extend along their lines to the true corner
    # the 4-connected MRF measures boundaries in the L1 metric: the corner ties with the
    # diagonal there and the fill bias settles it, so it is no test of completion
    assert problem.energy(truth) <= problem.energy(ising8)


def test_printed_hierarchy_makes_hallucinated_lines_free():
    """Eq. 8.8 as printed: an uncut hallucinated child zeroes its whole hierarchy's cost."""
    observed, truth, groups, problem = corner_problem("printed", hallucinate=True)
    assert any(len(h) > 1 for h in groups.hierarchies)
    base_truth = problem._unary_and_ising(truth)
    # every hierarchy has an uncut child, so the true square's boundary costs nothing at all
    assert problem.energy(truth) - base_truth == 0.0
    assert problem.energy_flat(truth) - base_truth > 0.0
    # ... so its minimiser is free to leave the shape: here it completes the corner wrongly,
    # where the exclusive reading (test above) completes it exactly
    printed = solve_ccrf(problem)
    hidden = observed == -1
    assert problem.energy(printed.labels) <= problem.energy(truth)
    assert int((printed.labels != truth)[hidden].sum()) > 0


def test_line_hough_recovers_a_planted_line():
    y = np.zeros((50, 60), np.int8)
    rows, cols = np.mgrid[:50, :60]
    theta, rho = np.radians(30.0), 25.0
    y[cols * np.cos(theta) + rows * np.sin(theta) > rho] = 1
    lines = detect_lines(y, grid_edges(y.shape), EdgeGroupConfig())
    best = lines[0]
    assert abs(np.degrees(best.theta) - 30.0) < 1.0 and abs(best.rho - rho) <= 1.5
    group = line_group(grid_edges(y.shape), best.theta, best.rho)
    cut = grid_edges(y.shape).cut(y == 1)
    # the line's group covers nearly every observed transition
    assert cut[group].sum() >= 0.9 * cut.sum()


def test_hard_constant_exceeds_any_edge_sum():
    assert HARD > 1e9
