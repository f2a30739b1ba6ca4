"""Speed of chapter 6's frame-level methods on one 640x480 frame, one core (issue 19).

Targets (issue 19): the two-stage model <= 2 s per image; joint inference after pruning median
<= 5 s per image. A model is trained once on small box-world frames (160x120, reduced sizes:
its weights only decide how many exemplars are selected and kept) and predicts a box-world
frame rendered at 640x480 at full working resolution (``work_scale = 1``, SLIC 2,000
superpixels). Reported per call, as CPU seconds (``time.process_time``, one thread):

- two-stage: the whole ``predict`` (geometry pass, cues, boundary map, UCM tree, CP-SAT cut,
  SLIC, features, alpha-expansion) and the stage-2 part alone;
- joint: MPLP after pruning (``solve_mplp`` on the pruned eq. 6.9 problem of that frame); one
  vectorised pass beside the obvious pass (:func:`obvious_pass`: the same blocks, the pairwise
  block edge by edge instead of one matching of edges at a time).

Run: ``.venv/bin/python -m pytest -q -s bench/bench_instance_methods.py --benchmark-only``
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from nyud.baselines.instance.methods import ExemplarJointUAP, ExemplarTwoStage, JointConfig
from nyud.baselines.interface import Sample, TrainingSet
from nyud.baselines.toyscenes import VOCABULARY, random_scene, render

CFG = JointConfig(boundary_rounds=8, boundary_pixels=3000, bcfw_passes=4, max_count=3, assignment_passes=4,
                  mplp_passes=20, tau_grid="1", exemplar_scale_grid="1", pairwise_scale_grid="1",
                  validation_fraction=0.0, slic_segments=2000)


@pytest.fixture(scope="module")
def setup():
    with threadpool_limits(1):
        rng = np.random.default_rng(0)
        samples = []
        for i in range(4):
            frame, ann, intr = render(random_scene(rng), width=160, height=120, seed=i, noise=0.001,
                                      names=VOCABULARY, frame_id=f"toy_{i:04d}/d-{i}.0-0")
            samples.append(Sample(frame, ann))
        small = dict(CFG.__dict__, slic_segments=120)
        model = ExemplarJointUAP(JointConfig(**small)).train(TrainingSet.from_samples(samples, intr))
        joint = ExemplarJointUAP(CFG)
        joint.set_state(model.state())
        two = ExemplarTwoStage(CFG)
        two.set_state(model.state())
        big, _, big_intr = render(random_scene(np.random.default_rng(7)), width=640, height=480, seed=7,
                                  noise=0.001, names=VOCABULARY, frame_id="toy_big/d-7.0-0")
        ef = joint._frame(big, big_intr)
        yield {"joint": joint, "two": two, "frame": big, "intr": big_intr, "ef": ef}


def _cpu(fn, *args):
    t0 = time.process_time()
    out = fn(*args)
    return out, time.process_time() - t0


def test_two_stage_predict_640x480(benchmark, setup):
    with threadpool_limits(1):
        two, ef = setup["two"], setup["ef"]
        pred, whole = _cpu(lambda: two.predict(setup["frame"], camera=setup["intr"]))
        _, stage2 = _cpu(two.predict_exemplar_frame, ef)
        benchmark.pedantic(two.predict_exemplar_frame, args=(ef,), rounds=2, iterations=1)
    print(f"\ntwo-stage 640x480: whole predict {whole:.2f} CPU s (target <= 2 s: "
          f"{'met' if whole <= 2 else 'NOT met'}), after the tree (cut + SLIC + features + expansion) "
          f"{stage2:.2f} CPU s; {pred.info['exemplars']} exemplars, {pred.info['sites']} superpixels, "
          f"tree of {pred.info['nodes']} nodes")
    assert pred.labels.shape == (480, 640)


def _pruned_problem(setup):
    from nyud.baselines.instance.assignment import AssignmentInput
    from nyud.baselines.instance.joint import joint_problem

    joint, ef = setup["joint"], setup["ef"]
    sites = joint._sites(ef)
    sx = joint._standardised(ef)
    keep = joint.pruner_.keep(sx.features)
    live = np.flatnonzero(keep.any(axis=1))
    part = joint._site_input(ef, sites, live, np.ones(live.size, np.int64))
    feats = np.zeros((part.features.shape[0], ef.tree.num_nodes, part.features.shape[2]))
    feats[:, live] = part.features
    xa = AssignmentInput(feats, np.ones(ef.tree.num_nodes, np.int64), part.edges, part.pair_features)
    return joint_problem(sx, joint._model(), joint.w_, xa, joint._assignment_model(), joint.w_assign_,
                         exemplar_keep=keep, scales=joint._scales())


def obvious_pass(st) -> None:
    """One MPLP pass with the same blocks, the pairwise block edge by edge (a Python loop)."""
    st.update_tree()
    for mm in range(st.m):
        if st.support[mm].size:
            st.update_agree(mm)
    for kk in range(1, st.k + 1):
        st.update_card(kk)
    for f in range(len(st.pb.edges)):          # edge by edge: one edge is its own matching
        st.update_pairs(np.array([f]))


def test_joint_mplp_after_pruning_640x480(benchmark, setup):
    from nyud.baselines.inference.mplp import MPLPConfig, _State, solve_mplp

    with threadpool_limits(1):
        pb = _pruned_problem(setup)
        cfg = MPLPConfig(max_passes=setup["joint"].config.mplp_passes)
        res, cpu = _cpu(solve_mplp, pb, cfg)
        benchmark.pedantic(solve_mplp, args=(pb, cfg), rounds=2, iterations=1)
        st = _State(pb)
        _, one_vec = _cpu(st.one_pass)
        st = _State(pb)
        _, one_obv = _cpu(obvious_pass, st)
    n, nl = pb.pixel_score.shape
    print(f"\njoint MPLP after pruning, 640x480 (N={n} superpixels, M={pb.num_exemplars} exemplars, "
          f"L={nl} labels, F={len(pb.edges)} edges): {res.iterations} passes {cpu:.2f} CPU s (target <= 5 s: "
          f"{'met' if cpu <= 5 else 'NOT met'}), dual {res.info['dual']:.2f}, score {res.info['score']:.2f}, "
          f"gap {res.info['gap']:.2f}; one pass {one_vec:.3f} CPU s vs the obvious pass {one_obv:.3f} CPU s")
    assert np.all(np.diff(res.trace) <= 1e-6 * np.maximum(1, np.abs(np.array(res.trace[1:]))))
