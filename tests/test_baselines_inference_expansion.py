"""Alpha-expansion on per-edge Potts energies (baselines/inference): brute force, monotone traces,
local optimality, agreement with PyMaxflow's aexpansion_grid where it applies."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from maxflow.fastmin import aexpansion_grid

from nyud.baselines.inference.expansion import (
    GridExpansion,
    alpha_expansion,
    expansion_move,
    grid_connectivity,
)
from nyud.baselines.inference.potts import PottsEnergy, grid_edges, grid_offset_of_edges, grid_pairs


def brute_force(energy: PottsEnergy) -> float:
    n, n_labels = energy.unary.shape
    return min(energy.energy(np.array(y)) for y in itertools.product(range(n_labels), repeat=n))


def brute_force_move(energy: PottsEnergy, labels: np.ndarray, alpha: int) -> float:
    """Lowest energy over every expansion move of ``alpha`` from ``labels`` (enumerated)."""
    best = np.inf
    for take in itertools.product((False, True), repeat=labels.size):
        y = np.where(np.array(take), alpha, labels)
        best = min(best, energy.energy(y))
    return best


def tiny_grid(seed: int, h: int, w: int, n_labels: int, connectivity: int) -> PottsEnergy:
    rng = np.random.default_rng(seed)
    unary = rng.uniform(0, 3, (h, w, n_labels))
    n_edges = len(grid_edges((h, w), connectivity=connectivity))
    return PottsEnergy.on_grid(unary, rng.uniform(0, 2, n_edges), connectivity=connectivity)


def test_energy_by_hand():
    # 1x3 chain, labels (0, 1, 1): unaries 1 + 5 + 6, one cut edge (0-1) of weight 2
    energy = PottsEnergy(unary=[[1, 4], [2, 5], [3, 6]], edges=[[0, 1], [1, 2]], weights=[2.0, 7.0])
    assert energy.energy(np.array([0, 1, 1])) == 1 + 5 + 6 + 2
    assert energy.energy(np.array([0, 0, 1])) == 1 + 2 + 6 + 7


def test_grid_edges_and_pairs_agree():
    edges = grid_edges((3, 4), connectivity=8)
    index = np.arange(12).reshape(3, 4)
    pairs = np.concatenate([np.stack([a.ravel(), b.ravel()], 1) for a, b in grid_pairs(index, connectivity=8)])
    assert np.array_equal(edges, pairs)
    # 4-conn: 3*3 right + 2*4 down; 8-conn adds 2*3 per diagonal; every pair is a true neighbour
    assert len(grid_edges((3, 4))) == 17 and len(edges) == 17 + 12
    r, c = np.divmod(edges, 4)
    assert np.all(np.abs(r[:, 0] - r[:, 1]) <= 1) and np.all(np.abs(c[:, 0] - c[:, 1]) <= 1)
    assert len(set(map(tuple, np.sort(edges, axis=1)))) == len(edges)
    assert np.bincount(grid_offset_of_edges((3, 4), connectivity=8)).tolist() == [9, 8, 6, 6]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), h=st.integers(1, 2), w=st.integers(2, 3),
       connectivity=st.sampled_from([4, 8]))
def test_two_labels_reach_the_brute_force_minimum(seed, h, w, connectivity):
    # with two labels a labelling that no expansion improves is a global minimum (submodularity)
    energy = tiny_grid(seed, h, w, 2, connectivity)
    result = alpha_expansion(energy)
    assert result.status == "converged"
    assert result.energy == pytest.approx(brute_force(energy), abs=1e-9)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), connectivity=st.sampled_from([4, 8]))
def test_three_labels_sandwich_and_local_optimality(seed, connectivity):
    energy = tiny_grid(seed, 2, 3, 3, connectivity)
    result = alpha_expansion(energy)
    oracle = brute_force(energy)
    assert result.energy == pytest.approx(energy.energy(result.labels), abs=1e-12)
    # Boykov et al. 2001, Thm 6.1 (Potts, non-negative unaries): E(expansion) <= 2 E(optimum)
    assert oracle - 1e-9 <= result.energy <= 2 * oracle + 1e-9
    flat = result.labels.ravel()
    for alpha in range(3):  # no enumerated expansion move lowers the returned energy
        assert brute_force_move(energy, flat, alpha) >= result.energy - 1e-9


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), alpha=st.integers(0, 2))
def test_one_move_is_the_best_move(seed, alpha):
    # the graph cut (with its pruning of variables that cannot switch) finds the optimal move
    rng = np.random.default_rng(seed)
    energy = tiny_grid(seed, 2, 3, 3, 8)
    labels = rng.integers(0, 3, 6)
    moved = expansion_move(energy, labels, alpha)
    assert set(np.flatnonzero(moved != labels)) <= set(np.flatnonzero(moved == alpha))
    assert energy.energy(moved) == pytest.approx(brute_force_move(energy, labels, alpha), abs=1e-9)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), alpha=st.integers(0, 2), connectivity=st.sampled_from([4, 8]))
def test_grid_move_is_the_best_move(seed, alpha, connectivity):
    # the grid builder (pruned pixels left out or every pixel a node; reused graph) finds the optimal move
    rng = np.random.default_rng(seed)
    energy = tiny_grid(seed, 2, 4, 3, connectivity)
    grid = GridExpansion(energy, connectivity)
    assert grid_connectivity(energy) == connectivity
    for dense in (0.0, 1.0, 0.0):  # every pixel a node, pruned pixels left out; the graph is reused
        grid.dense_fraction = dense
        labels = rng.integers(0, 3, (2, 4))
        moved = grid.move(labels, alpha)
        assert set(np.flatnonzero(moved != labels)) <= set(np.flatnonzero(moved == alpha))
        assert grid.energy(moved) == pytest.approx(energy.energy(moved), abs=1e-9)
        assert energy.energy(moved) == pytest.approx(brute_force_move(energy, labels.ravel(), alpha), abs=1e-9)


def test_grid_move_with_pruned_pixels_is_the_best_move():
    # strong unaries: many pixels fail the reach test and stay out of the graph, exactly
    rng = np.random.default_rng(5)
    pruned_moves = 0
    for seed in range(12):
        energy = PottsEnergy.on_grid(rng.uniform(0, 12, (3, 3, 3)), rng.uniform(0, 1.5, 12))
        grid = GridExpansion(energy, 4)
        grid.dense_fraction = 1.0 if seed % 2 else 0.0
        labels = rng.integers(0, 3, (3, 3))
        alpha = seed % 3
        delta = grid.unary[alpha] - grid.current(labels)
        pruned_moves += bool(np.any((labels != alpha) & (delta > grid.reach)))
        moved = grid.move(labels, alpha)
        assert energy.energy(moved) == pytest.approx(brute_force_move(energy, labels.ravel(), alpha), abs=1e-9)
    assert pruned_moves >= 6


def test_grid_and_graph_builders_agree():
    # the same grid energy solved through the grid builder and as a plain graph (edges permuted,
    # so it is not detected as a grid) reaches the same energy
    rng = np.random.default_rng(7)
    for connectivity in (4, 8):
        unary = rng.uniform(0, 4, (9, 11, 4))
        n_edges = len(grid_edges((9, 11), connectivity=connectivity))
        energy = PottsEnergy.on_grid(unary, rng.uniform(0, 2, n_edges), connectivity=connectivity)
        perm = rng.permutation(n_edges)
        plain = PottsEnergy(unary=energy.unary, edges=energy.edges[perm], weights=energy.weights[perm],
                            shape=energy.shape)
        assert grid_connectivity(plain) is None
        fast, slow = alpha_expansion(energy), alpha_expansion(plain)
        assert fast.info["builder"] == "grid" and slow.info["builder"] == "graph"
        assert fast.status == slow.status == "converged"
        assert fast.energy == pytest.approx(slow.energy, rel=1e-12)
        assert np.array_equal(fast.labels, slow.labels)


def test_skipped_moves_cannot_improve():
    # after convergence every expansion of every label (brute-force best move) is no better,
    # although the solver skipped the moves it proved useless
    energy = tiny_grid(11, 3, 3, 4, 4)
    result = alpha_expansion(energy, max_cycles=20)
    assert result.status == "converged" and result.info["skipped"] > 0
    for alpha in range(4):
        assert brute_force_move(energy, result.labels.ravel(), alpha) >= result.energy - 1e-9


def test_bound_skip_is_exact():
    # cannot_improve and the flow certificate => no expansion of alpha lowers the energy (brute
    # force; labels with and without alpha pixels); both hold on such grids, the flow more often
    rng = np.random.default_rng(4)
    said_no = flow_said_no = 0
    for seed in range(40):
        connectivity = 4 if seed % 2 else 8
        unary = rng.uniform(0, 3, (2, 4, 3))
        unary[..., seed % 3] += rng.uniform(0, 4)  # a label often not worth taking
        n_edges = len(grid_edges((2, 4), connectivity=connectivity))
        energy = PottsEnergy.on_grid(unary, rng.uniform(0, 1.5, n_edges), connectivity=connectivity)
        grid = GridExpansion(energy, connectivity)
        grid.certificate_fraction = 1.0  # the flow's subgraph may be the whole (tiny) grid
        labels = rng.integers(0, 3, (2, 4)) if seed % 3 else np.argmin(grid.unary, axis=0)
        for alpha in range(3):
            best = brute_force_move(energy, labels.ravel(), alpha)
            bound = grid.cannot_improve(labels, alpha, grid.current(labels))
            flow = grid.certifies_no_improvement(labels, alpha, grid.current(labels))
            assert flow or not bound  # the flow certificate holds whenever the bound does
            if bound:
                said_no += 1
            if flow:
                flow_said_no += 1
                assert best >= grid.energy(labels) - 1e-9
    assert said_no >= 10 and flow_said_no >= said_no
    # by hand: every pixel of a 3x3 grid is 0; label 1 costs 0.5 more, but 1 less at the centre,
    # whose four edges (weight 1) make switching it alone cost 4 - 1: the bound fails there (slack
    # -1), the flow (0.5 from each neighbour) proves that no expansion of 1 helps, and it is right
    unary = np.zeros((3, 3, 2))
    unary[..., 1] = 0.5
    unary[1, 1, 1] = -1.0
    energy = PottsEnergy.on_grid(unary, 1.0)
    grid, labels = GridExpansion(energy, 4), np.zeros((3, 3), int)
    grid.certificate_fraction = 1.0
    assert not grid.cannot_improve(labels, 1, grid.current(labels))
    assert grid.certifies_no_improvement(labels, 1, grid.current(labels))
    assert brute_force_move(energy, labels.ravel(), 1) == energy.energy(labels) == 0.0
    unary[1, 1, 1] = -4.5  # now switching the centre alone gains 0.5: not proven, and a move helps
    energy = PottsEnergy.on_grid(unary, 1.0)
    grid = GridExpansion(energy, 4)
    grid.certificate_fraction = 1.0
    assert not grid.certifies_no_improvement(labels, 1, grid.current(labels))
    assert brute_force_move(energy, labels.ravel(), 1) < 0.0


def test_bound_skip_gives_the_same_labelling(monkeypatch):
    # skipping the moves the bound proves useless leaves the labelling every move would give
    rng = np.random.default_rng(8)
    cases = []
    for seed in range(6):
        unary = rng.uniform(0, 6, (14, 17, 5))
        unary[..., 4] += 4.0 * (seed % 2)  # a label that is rarely worth taking
        weights = rng.uniform(0, 1.0 + 2 * (seed % 3), len(grid_edges((14, 17))))
        cases.append(PottsEnergy.on_grid(unary, weights))
    with_skip = [alpha_expansion(e) for e in cases]
    monkeypatch.setattr(GridExpansion, "may_improve", lambda self, labels, alpha, current, settled=False: True)
    without = [alpha_expansion(e) for e in cases]
    assert sum(a.info["skipped"] for a in with_skip) > sum(b.info["skipped"] for b in without)
    for a, b in zip(with_skip, without):
        assert np.array_equal(a.labels, b.labels) and a.energy == b.energy and a.status == b.status


def test_energy_never_rises_and_inputs_untouched():
    rng = np.random.default_rng(3)
    unary = rng.uniform(0, 4, (12, 15, 4))
    weights = rng.uniform(0, 3, len(grid_edges((12, 15))))
    init = rng.integers(0, 4, (12, 15))
    kept = unary.copy(), weights.copy(), init.copy()
    energy = PottsEnergy.on_grid(unary, weights)
    result = alpha_expansion(energy, init=init)
    assert np.all(np.diff(result.trace) <= 1e-12)
    assert result.trace[0] == pytest.approx(energy.energy(init))
    assert result.trace[-1] == result.energy < result.trace[0]
    assert result.labels.shape == (12, 15) and result.bound == -np.inf
    assert all(np.array_equal(a, b) for a, b in zip((unary, weights, init), kept))
    assert not energy.unary.flags.writeable


def test_no_edges_is_the_argmin():
    rng = np.random.default_rng(0)
    unary = rng.uniform(0, 1, (7, 3))
    result = alpha_expansion(PottsEnergy(unary=unary, edges=np.zeros((0, 2), int), weights=np.zeros(0)))
    assert result.status == "optimal"
    assert np.array_equal(result.labels, unary.argmin(axis=1))


def test_uniform_weights_match_aexpansion_grid():
    # the "None" variant (one weight on every edge of a 4-connected grid) is what aexpansion_grid solves
    rng = np.random.default_rng(1)
    unary = rng.uniform(0, 5, (30, 40, 5))
    ref = aexpansion_grid(unary, 2.0 * (1 - np.eye(5)), max_cycles=20)
    result = alpha_expansion(PottsEnergy.on_grid(unary, 2.0), max_cycles=20)
    assert result.status == "converged"
    assert np.array_equal(result.labels, ref)


def test_bad_energies_are_refused():
    with pytest.raises(ValueError, match="weights"):
        PottsEnergy(unary=np.zeros((2, 2)), edges=[[0, 1]], weights=[-1.0])
    with pytest.raises(ValueError, match="edges"):
        PottsEnergy(unary=np.zeros((2, 2)), edges=[[0, 2]], weights=[1.0])
    with pytest.raises(ValueError, match="finite"):
        PottsEnergy(unary=np.array([[np.inf, 0], [0, 0]]), edges=[[0, 1]], weights=[1.0])
