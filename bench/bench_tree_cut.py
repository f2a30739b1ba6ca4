"""Speed of global tree cutting (thesis section 5.9.4; figures in docs/global-tree-cut.md).

One benchmark per target of the issue, each over every case below (trees of 200-2,000
regions, 20 classes), with the obvious implementation beside it in the same run:

- ``test_target_inference_median_0_5s``: test-time inference with pairwise terms (eqs.
  5.7-5.12), median over the cases <= 0.5 s. Ours: ``solve_tree_cut(solver="auto")`` (the exact
  reduction of ``dominated_regions``, then CP-SAT); beside it: CP-SAT on the whole program
  (no reduction), and HiGHS on the reduced one.
- ``test_target_loss_augmented_median_2s``: loss-augmented inference with the coverage loss
  (eqs. 5.17-5.21), median <= 2 s. Ours: the reduction, then the exact branch and bound over
  the LP with warm-started GLOP (``cut_branch_and_bound``, solver ``"glop-bb"``) on the epigraph
  rows of the loss (``cut_program.epigraph_applies``); beside it: HiGHS's branch and bound on the
  same rows (ours before), HiGHS with the o variables of eqs. 5.18-5.20, and CP-SAT on the whole
  program (the thesis's formulation as written).
- ``test_target_loss_augmented_full_resolution_after_training_2s``: the loss-augmented oracle
  on a full-resolution learned tree after training, every stored case <= 2 s: real BCFW
  oracle problems (``bench/data/tree_cut_oracles.npz``, ``bench/make_tree_cut_oracles.py``:
  the benchmark dataset, w after 1-3 passes, 720-1,173 nodes). Ours: as above (with the path
  rows of the negative pairwise terms, ``cut_program.path_pair_rows``); beside it: HiGHS on the
  same rows (ours before; 4-59 CPU s on these during training with the formulation before the
  path rows) and CP-SAT.
- ``test_hard_training_oracles``: the slowest loss-augmented oracles of a benchmark training
  (``bench/data/tree_cut_hard_oracles.npz``: two of the five oracles over 15 CPU s in the first
  two passes of the validation run C = 1 of ``instance-global-seg-cnn`` on the session-8
  benchmark build, trees of 1,422 and 1,690 nodes; 100 and 113 CPU s in that run, stopped
  unproven at 5,000 LPs). Ours: the branch and bound for 200 LPs, then CP-SAT from its incumbent
  (``cut_program.BB_HANDOVER_NODES``); beside it: the branch and bound alone (capped at 1,000 LPs
  here to keep the bench short) and CP-SAT alone. No target of the issue applies to single
  cases (its target is the sweep's median); the figure is the time of the slowest oracles,
  which hold up a whole batch of BCFW's pass.
- ``test_target_a3_dp_10ms``: the A.3 DP without pairwise terms, every case <= 10 ms; beside
  it HiGHS on the same problem.

Cases: ``random`` — a 240x320 image of Voronoi leaves merged in rounds of random adjacent
matchings (a UCM-like tree of ~10 levels, ~200 and ~2,000 nodes), random unary scores and
random pairwise scores of both signs (N(0, 0.5)) on the adjacent coexisting nodes, ~40
ground-truth regions: a frustrated stress case, harder than learned potentials; ``learned`` —
real trees and potentials of trained models (``bench/data/tree_cut_cases.npz``, written by
``bench/make_tree_cut_cases.py``; 387-1,562 nodes).

Limits per solve (``LIMITS``): 5,000 HiGHS nodes, 20 CP-SAT deterministic seconds, 600 wall
seconds as a backstop, so a stopped solve stops at the same point however loaded the machine
is. Times are process CPU seconds (``time.process_time``, one thread: the machine may be shared),
per case the median of ``TRIALS`` solves for ours and one solve for each alternative; every
solve is exact unless its status says ``time_limit``, and the alternatives' optima are checked
against ours. The pytest-benchmark figure of each test is one sweep over all cases (ours); the
printed lines give the per-case times, the median and whether the target is met.

Run (idle machine): ``OMP_NUM_THREADS=1 .venv/bin/python -m pytest -q -s bench/bench_tree_cut.py
--benchmark-only -p no:cacheprovider``
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from nyud.baselines.hierarchy.adjacency import region_adjacency
from nyud.baselines.hierarchy.trees import tree_from_levels
from nyud.baselines.inference.result import SolveResult
from nyud.baselines.inference.tree_cut import (
    TreeCutProblem,
    bottom_up_order,
    coverage_loss_block,
    solve_tree_cut,
    tree_cut_dp,
)
from nyud.baselines.segmentation.region_potentials import pair_features
from nyud.metrics.cub import node_overlaps

H, W = 240, 320
K = 20
SIZES = {200: 100, 2000: 1000}  # target nodes -> leaves
TRIALS = 3
# per solve: work limits (HiGHS nodes, CP-SAT deterministic seconds: the same stopping point under
# any load) and a wall-clock backstop; a stopped solve is reported ("time_limit"), not hidden
LIMITS = {"node_limit": 5000, "deterministic_time": 20.0, "time_limit": 600.0}


def voronoi(rng, n):
    seeds = rng.integers(0, [H, W], size=(n, 2))
    pixels = np.indices((H, W)).reshape(2, -1).T
    return cKDTree(seeds).query(pixels)[1].reshape(H, W).astype(np.int64)


def random_tree(rng, leaves):
    levels = [voronoi(rng, leaves)]
    while levels[-1].max() > 0:
        lab = levels[-1]
        n = int(lab.max()) + 1
        adj = region_adjacency(lab, n)
        group = np.arange(n)
        used = np.zeros(n, bool)
        for a, b in rng.permutation(adj.edges):
            if not used[a] and not used[b] and rng.random() < 0.8:
                group[b] = a
                used[a] = used[b] = True
        _, nxt = np.unique(group, return_inverse=True)
        if nxt.max() == n - 1:  # nothing merged: merge everything
            nxt = np.zeros(n, np.int64)
        levels.append(nxt[lab])
    tree, altitudes = tree_from_levels(levels, list(range(len(levels))))
    return tree, altitudes


def case(nodes, seed=0):
    rng = np.random.default_rng(seed)
    tree, altitudes = random_tree(rng, SIZES[nodes])
    prob = rng.random((H, W))
    edges, _ = pair_features(tree, altitudes, prob)
    truth = voronoi(rng, 40) + 1
    _, gt_sizes, _, inter, iou = node_overlaps(tree, truth)
    r = tree.num_nodes
    problem = TreeCutProblem(tree.parent, rng.normal(size=r), rng.normal(size=(r, K)), edges,
                             0.5 * rng.normal(size=len(edges)))
    loss = coverage_loss_block(inter, iou, gt_sizes, total=float(gt_sizes.sum()))
    return tree, problem, loss


CASES_FILE = Path(__file__).parent / "data" / "tree_cut_cases.npz"


def learned_cases() -> list[tuple[str, TreeCutProblem, object]]:
    """The stored real problems (``make_tree_cut_cases.py``), or none."""
    if not CASES_FILE.exists():
        return []
    data = np.load(CASES_FILE, allow_pickle=False)
    out = []
    for name in sorted({k.split("/")[0] for k in data.files}):
        def get(key, name=name):
            return data[f"{name}/{key}"]

        problem = TreeCutProblem(get("parent"), get("region").astype(np.float64),
                                 get("classes").astype(np.float64), get("edges"),
                                 get("pair").astype(np.float64))
        inter = get("inter").astype(np.float64)
        loss = coverage_loss_block(inter, get("iou").astype(np.float64), get("gt_sizes"),
                                   total=float(get("gt_sizes").sum()))
        out.append((f"learned {name}", problem, loss))
    return out


ORACLES_FILE = Path(__file__).parent / "data" / "tree_cut_oracles.npz"
HARD_ORACLES_FILE = Path(__file__).parent / "data" / "tree_cut_hard_oracles.npz"


def trained_oracle_cases(path: Path = ORACLES_FILE) -> list[tuple[str, TreeCutProblem, float]]:
    """The stored oracle problems of a BCFW run (``make_tree_cut_oracles.py``): each as the
    loss-augmented problem (coverage loss with its constant) and the CPU s it took in training."""
    from nyud.metrics.cut_program import OverlapBlock

    if not path.exists():
        return []
    data = np.load(path, allow_pickle=False)
    out = []
    for name in sorted({k.split("/")[0] for k in data.files}):
        def get(key, name=name):
            return data[f"{name}/{key}"]

        mask = get("candidates")
        block = OverlapBlock(get("iou"), get("theta"), np.zeros(mask.shape[0]),
                             tuple(np.flatnonzero(row) for row in mask))
        problem = TreeCutProblem(get("parent").astype(np.int64), get("region"), get("classes"),
                                 get("edges").astype(np.int64), get("pair"), loss=block,
                                 loss_constant=float(get("offset")))
        out.append((name, problem, float(get("cpu"))))
    return out


def all_cases():
    out = []
    for nodes in sorted(SIZES):
        _, problem, loss = case(nodes)
        out.append((f"random R={problem.num_nodes}", problem, loss))
    return out + learned_cases()


CASES = all_cases()


def cpu_timed(fn, trials=TRIALS):
    """Median CPU seconds of ``trials`` calls (``time.process_time``) and the last result."""
    out = []
    result = None
    for _ in range(trials):
        t0 = time.process_time()
        result = fn()
        out.append(time.process_time() - t0)
    return statistics.median(out), result


def _warm_up():
    # the first HiGHS solve of a process loads the library (~0.5 s): not part of a solve
    _, problem, _ = case(200)
    solve_tree_cut(problem, solver="highs")


def _sweep(benchmark, label, target, limit_word, ours, others, *, statistic="median"):
    """Time ``ours`` (median of TRIALS) and each alternative (once) on every case; print a
    per-case line and the target's verdict; return the per-case CPU seconds of ours."""
    _warm_up()
    rows = []

    def run_ours():
        for name, problem, loss in CASES:
            t, result = cpu_timed(lambda p=problem, lo=loss: ours(p, lo), TRIALS)
            rows.append((name, problem, loss, t, result))

    benchmark.pedantic(run_ours, rounds=1, iterations=1)
    times = []
    for name, problem, loss, t, result in rows:
        parts = [f"ours {t:.4f} CPU s ({result.status}, {result.info.get('solver', 'dp')})"]
        for other_name, other in others:
            t_o, r_o = cpu_timed(lambda p=problem, lo=loss, f=other: f(p, lo), 1)
            if r_o.status == result.status == "optimal":
                assert r_o.energy == pytest.approx(result.energy, abs=1e-6)
            parts.append(f"{other_name} {t_o:.4f} CPU s ({r_o.status})")
        times.append(t)
        print(f"\n[{label}] {name}, R={problem.num_nodes}, E={len(problem.edges)}: " + "; ".join(parts))
    value = statistics.median(times) if statistic == "median" else max(times)
    benchmark.extra_info.update({"per_case_cpu_s": dict(zip([r[0] for r in rows], times)),
                                 statistic: value, "target": target})
    verdict = "MET" if value <= target else "NOT MET"
    print(f"\n[{label}] {statistic} over {len(times)} cases {value:.4f} CPU s; target {limit_word} "
          f"{target:g} s: {verdict}")
    return times


@pytest.mark.benchmark(timer=time.process_time)
def test_target_inference_median_0_5s(benchmark):
    def ours(problem, _):
        return solve_tree_cut(problem, solver="auto", **LIMITS)

    def unreduced_cp_sat(problem, _):
        return solve_tree_cut(problem, solver="cp-sat", reduce_regions=False, **LIMITS)

    def highs(problem, _):
        return solve_tree_cut(problem, solver="highs", **LIMITS)

    _sweep(benchmark, "inference with pairwise terms", 0.5, "median <=", ours,
           [("unreduced CP-SAT", unreduced_cp_sat), ("HiGHS", highs)])


@pytest.mark.benchmark(timer=time.process_time)
def test_target_loss_augmented_median_2s(benchmark):
    from dataclasses import replace

    import nyud.metrics.cut_program as cut_program

    def ours(problem, loss):
        return solve_tree_cut(replace(problem, loss=loss), solver="auto", **LIMITS)

    def highs_o_variables(problem, loss):
        applies = cut_program.epigraph_applies
        cut_program.epigraph_applies = lambda program: False  # eqs. 5.18-5.20 as written
        try:
            return solve_tree_cut(replace(problem, loss=loss), solver="highs", **LIMITS)
        finally:
            cut_program.epigraph_applies = applies

    def unreduced_cp_sat(problem, loss):
        return solve_tree_cut(replace(problem, loss=loss), solver="cp-sat", reduce_regions=False,
                              **LIMITS)

    def highs(problem, loss):
        return solve_tree_cut(replace(problem, loss=loss), solver="highs", **LIMITS)

    _sweep(benchmark, "loss-augmented inference", 2.0, "median <=", ours,
           [("HiGHS", highs), ("HiGHS with o variables", highs_o_variables),
            ("unreduced CP-SAT", unreduced_cp_sat)])


@pytest.mark.benchmark(timer=time.process_time)
def test_target_a3_dp_10ms(benchmark):
    # the DP's inputs (A.3 unary θ^r + max_k θ^s, bottom-up order) are prepared outside the timing
    prepared = {}
    for _, problem, _ in CASES:
        unary = replace_pairs(problem)
        node_score, best = unary.selected_score()
        prepared[id(problem)] = (unary, node_score, best, bottom_up_order(unary.parent))

    def ours(problem, _):
        unary, node_score, best, order = prepared[id(problem)]
        dp = tree_cut_dp(unary.parent, node_score, order=order)
        return SolveResult(np.where(dp.labels, best, 0), dp.energy + float(unary.unselected().sum()),
                           dp.bound, "optimal", iterations=0, seconds=0.0, info={"solver": "dp"})

    def highs(problem, _):
        return solve_tree_cut(prepared[id(problem)][0], solver="highs")

    _sweep(benchmark, "A.3 DP", 0.010, "every case <=", ours, [("HiGHS", highs)], statistic="max")


def replace_pairs(problem):
    from dataclasses import replace

    return replace(problem, edges=np.zeros((0, 2), np.int64), pair_score=np.zeros(0))


@pytest.mark.benchmark(timer=time.process_time)
def test_target_loss_augmented_full_resolution_after_training_2s(benchmark):
    """Loss-augmented oracle on a full-resolution learned tree after training: the BCFW oracle
    problems of ``bench/data/tree_cut_oracles.npz`` (benchmark dataset, 720-1,173 nodes, w after
    1-3 passes), each <= 2 s. Ours: ``solve_tree_cut(solver="auto")`` (the GLOP branch and bound,
    epigraph rows and ``cut_program.path_pair_rows``); beside it: HiGHS on the same rows (ours
    before) and CP-SAT."""
    cases = trained_oracle_cases()
    if not cases:
        pytest.skip(f"{ORACLES_FILE} is missing (bench/make_tree_cut_oracles.py writes it)")
    _warm_up()

    def ours(problem):
        return solve_tree_cut(problem, solver="auto", **LIMITS)

    def highs(problem):
        return solve_tree_cut(problem, solver="highs", **LIMITS)

    def cp_sat(problem):
        return solve_tree_cut(problem, solver="cp-sat", **LIMITS)

    rows = []

    def run_ours():
        for name, problem, _ in cases:
            rows.append((name, problem, *cpu_timed(lambda p=problem: ours(p), 1)))

    benchmark.pedantic(run_ours, rounds=1, iterations=1)
    times = []
    for (name, problem, in_training), (_, _, t, result) in zip(cases, rows):
        parts = [f"ours {t:.3f} CPU s ({result.status})", f"in training {in_training:.2f} CPU s"]
        for other_name, other in (("HiGHS", highs), ("CP-SAT", cp_sat)):
            t_o, r_o = cpu_timed(lambda p=problem, f=other: f(p), 1)
            if r_o.status == result.status == "optimal":
                assert r_o.energy == pytest.approx(result.energy, abs=1e-6)  # the same optimum
            parts.append(f"{other_name} {t_o:.3f} CPU s ({r_o.status})")
        times.append(t)
        print(f"\n[oracle after training] {name}, R={problem.num_nodes}, E={len(problem.edges)}: "
              + "; ".join(parts))
    worst = max(times)
    benchmark.extra_info.update({"per_case_cpu_s": dict(zip([c[0] for c in cases], times)),
                                 "max": worst, "target": 2.0})
    print(f"\n[oracle after training] max over {len(times)} cases {worst:.3f} CPU s; target every "
          f"case <= 2 s: {'MET' if worst <= 2.0 else 'NOT MET'}")


@pytest.mark.benchmark(timer=time.process_time)
def test_hard_training_oracles(benchmark):
    """The slowest oracles of a benchmark training (module docstring): ours (branch and bound,
    then CP-SAT) against the branch and bound alone and CP-SAT alone; all proven optima agree."""
    import nyud.metrics.cut_program as cut_program

    cases = trained_oracle_cases(HARD_ORACLES_FILE)
    if not cases:
        pytest.skip(f"{HARD_ORACLES_FILE} is missing")
    _warm_up()
    rows = []

    def run_ours():
        for _name, problem, _ in cases:
            rows.append(cpu_timed(lambda p=problem: solve_tree_cut(p, solver="auto", **LIMITS), 1))

    benchmark.pedantic(run_ours, rounds=1, iterations=1)

    def branch_and_bound_alone(problem):
        budget = cut_program.BB_HANDOVER_NODES
        cut_program.BB_HANDOVER_NODES = 1000
        try:
            return solve_tree_cut(problem, solver="glop-bb", **{**LIMITS, "node_limit": 1000})
        finally:
            cut_program.BB_HANDOVER_NODES = budget

    times = []
    for (name, problem, in_training), (t, result) in zip(cases, rows):
        parts = [f"ours {t:.2f} CPU s ({result.status}, {result.info['solver']})",
                 f"in training {in_training:.1f} CPU s (5,000 LPs, not proven)"]
        for other_name, other in (("branch and bound alone, 1,000 LPs", branch_and_bound_alone),
                                  ("CP-SAT alone", lambda p: solve_tree_cut(p, solver="cp-sat", **LIMITS))):
            t_o, r_o = cpu_timed(lambda p=problem, f=other: f(p), 1)
            if r_o.status == result.status == "optimal":
                assert r_o.energy == pytest.approx(result.energy, abs=1e-6)
            parts.append(f"{other_name} {t_o:.2f} CPU s ({r_o.status})")
        times.append(t)
        print(f"\n[hard training oracle] {name}, R={problem.num_nodes}, E={len(problem.edges)}: "
              + "; ".join(parts))
    benchmark.extra_info.update({"per_case_cpu_s": dict(zip([c[0] for c in cases], times))})
    print(f"\n[hard training oracle] max over {len(times)} cases {max(times):.2f} CPU s "
          f"(in training: {max(c[2] for c in cases):.1f} CPU s, unproven)")
