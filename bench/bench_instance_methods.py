"""Issue 19's speed targets on a real-style full-resolution frame, one core, CPU seconds.

Targets (issue 19): joint inference after pruning, median <= 5 s per 640x480 image; the
two-stage model <= 2 s per image. The frame is ``bench/data/instance_frame_640x480.npz``
(:mod:`bench.make_instance_frame`: a demo test frame at ``work_scale = 1`` with this model's
boundary map, its UCM tree at the protocol's nine levels (657 nodes), normals and planes); the
model is ``bench/data/instance_exemplar_model.zip`` (:mod:`bench.make_instance_model`): a joint
(U+A+P) model with the registry defaults (full protocol, ``work_scale = 1``) trained on the first
8 demo training frames (6 fit, 2 validation). Its weights decide how many exemplars are selected
and kept; the stage-2 cost at the frame's eleven ground-truth objects (the eq. 6.8 exemplars) is
printed beside it, in case stage 1 selects fewer.

- ``test_two_stage_full_resolution``: the two-stage model from the frame's tree: the stage-1
  cut (exact reduction + HiGHS), SLIC (2,000), pixel-to-exemplar and transition features,
  alpha-expansion. Beside it, the obvious stage 1: CP-SAT on the unreduced model
  (time-limited, 10 deterministic s). The tree itself (geometry, cues, boundary map, UCM: shared
  with chapter 5) is not part of this target.
- ``test_joint_inference_after_pruning_full_resolution``: MPLP (20 passes, with decoding and the
  expansion refinement) on the frame's eq. 6.9 problem after exemplar and pixel-to-exemplar
  pruning; beside it, the obvious implementation (dense ``(N, L)`` belief tables, agreement
  blocks one exemplar at a time: ``MPLPConfig(dense=True)``), per pass and for the whole solve.

Run (idle machine): ``OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python
-m pytest -q -s bench/bench_instance_methods.py --benchmark-only --benchmark-timer=time.process_time``
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

DATA = Path(__file__).parent / "data"
FRAME = DATA / "instance_frame_640x480.npz"
MODEL = DATA / "instance_exemplar_model.zip"


def _cpu(fn, *args):
    t0 = time.process_time()
    out = fn(*args)
    return out, time.process_time() - t0


@pytest.fixture(scope="module")
def setup():
    from nyud.baselines import artifacts
    from nyud.baselines.instance.demo import _shared
    from nyud.baselines.instance.frames import ExemplarFrame, region_features
    from nyud.baselines.instance.methods import ExemplarTwoStage
    from nyud.metrics.cub import SegmentationTree

    joint = artifacts.load(MODEL)
    joint.config = dataclasses.replace(joint.config, work_scale=1.0, mplp_passes=20)
    two = _shared(ExemplarTwoStage, joint)
    z = np.load(FRAME)
    tree = SegmentationTree(z["leaf_map"].astype(np.int64), z["parent"].astype(np.int64))
    points = z["points"].astype(np.float64)
    prob = z["prob"].astype(np.float64) / 255.0
    rgb = z["rgb"]
    normals, plane_map = z["normals"].astype(np.float64), z["plane_map"].astype(np.int64)

    def frame():  # a fresh frame: nothing cached (cuts, LAB image, EGBS superpixels)
        return ExemplarFrame(str(z["frame_id"]), rgb.shape[:2], rgb, points, prob, tree,
                             region_features(tree, rgb, prob, points), normals=normals, plane_map=plane_map)

    return {"joint": joint, "two": two, "frame": frame, "truth": z["truth"].astype(np.int64)}


def test_two_stage_full_resolution(benchmark, setup):
    from nyud.baselines.inference.cardinality_cut import solve_cardinality_cut

    two, frame = setup["two"], setup["frame"]
    with threadpool_limits(1):
        ef = frame()
        pred, cpu = _cpu(two.predict_exemplar_frame, ef)
        cut = ef.__dict__["_cuts"]
        cut = next(iter(cut.values()))
        benchmark.pedantic(lambda: two.predict_exemplar_frame(frame()), rounds=3, iterations=1)
        cpu = float(benchmark.stats.stats.median)  # the timer is time.process_time on the lead's command
        pb = two._model().problem(two._standardised(ef), two.w_)
        t_cut = _cpu(solve_cardinality_cut, pb)[1]
        # stage 2 alone at the frame's objects: the eq. 6.8 exemplars of its ground-truth regions
        from nyud.baselines.instance.exemplars import exemplar_overlaps, pixel_assignment_selection

        ef2 = frame()
        nodes = np.unique(pixel_assignment_selection(exemplar_overlaps(ef2.tree, setup["truth"]), tau=two.tau_))
        sites, t_sites = _cpu(two._sites, ef2)
        _, t_objects = _cpu(two._assign, ef2, sites, nodes, np.ones(nodes.size, np.int64), two.w_assign_)
        obvious, t_obvious = _cpu(lambda: solve_cardinality_cut(pb, reduce=False, solver="cp-sat", time_limit=10.0))
    print(f"\ntwo-stage, 640x480 real-style frame (tree {ef.tree.num_nodes} nodes): median {cpu:.2f} s of 3 "
          f"(target <= 2 s: {'met' if cpu <= 2 else 'NOT met'}); {pred.info['exemplars']} exemplars, "
          f"{pred.info['sites']} superpixels. Stage 2 at the frame's {nodes.size} eq. 6.8 exemplars: SLIC "
          f"{t_sites:.2f} + features and expansion {t_objects:.2f} CPU s. Stage 1 alone {t_cut:.2f} CPU s ({cut.info['solver']}, "
          f"{cut.status}, {cut.info['free_pairs']} (node, class) pairs left of {pb.class_score.size}, score "
          f"{cut.energy:.5f}) vs the obvious CP-SAT on the whole model {t_obvious:.2f} CPU s ({obvious.status}, "
          f"score {obvious.energy:.5f})")
    assert pred.labels.shape == (480, 640)
    assert cut.energy >= obvious.energy - 1e-9


def test_joint_inference_after_pruning_full_resolution(benchmark, setup):
    from nyud.baselines.inference.mplp import MPLPConfig, _DenseState, _State, solve_mplp

    joint, frame = setup["joint"], setup["frame"]
    with threadpool_limits(1):
        ef = frame()
        sites = joint._sites(ef)
        (pb, keep), t_build = _cpu(joint._joint_problem, ef, sites, joint._scales())
        cfg = MPLPConfig(max_passes=joint.config.mplp_passes)
        runs = [_cpu(solve_mplp, pb, cfg) for _ in range(3)]
        benchmark.pedantic(solve_mplp, args=(pb, cfg), rounds=1, iterations=1)
        res, cpu = runs[0][0], float(np.median([r[1] for r in runs]))
        st = _State(pb)
        _, one_vec = _cpu(st.one_pass)
        st = _DenseState(pb)
        _, one_obv = _cpu(st.one_pass)
        dense, t_dense = _cpu(solve_mplp, pb, dataclasses.replace(cfg, dense=True))
    n, nl = pb.pixel_score.shape
    kept = int(np.isfinite(pb.pixel_score[:, 1:]).sum())
    print(f"\njoint inference after pruning, 640x480 real-style frame (tree {pb.num_exemplars} nodes; "
          f"N={n} superpixels, L={nl} labels, {kept} pixel-label pairs kept of {n * (nl - 1)}, F={len(pb.edges)} "
          f"edges; {int(keep.sum())} of {keep.size} exemplar labels kept): median {cpu:.2f} CPU s over 3 runs "
          f"(target <= 5 s: {'met' if cpu <= 5 else 'NOT met'}), {res.iterations} passes, dual "
          f"{res.info['dual']:.3f}, score {res.info['score']:.3f}, gap {res.info['gap']:.3f}; problem build "
          f"(pruners + features) {t_build:.2f} CPU s; one pass {one_vec:.3f} CPU s vs the obvious pass "
          f"{one_obv:.3f} CPU s (dense (N, L) tables, one exemplar at a time); the obvious solve "
          f"{t_dense:.2f} CPU s (dual {dense.info['dual']:.3f})")
    assert np.all(np.diff(res.trace) <= 1e-6 * np.maximum(1, np.abs(np.array(res.trace[1:]))))
