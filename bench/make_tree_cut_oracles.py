"""Write ``bench/data/tree_cut_oracles.npz``: real loss-augmented oracle problems of a BCFW run.

The target "loss-augmented oracle on a full-resolution learned tree after training" of
``bench_tree_cut.py`` needs the problems BCFW's oracles actually meet once ``w`` has moved away
from 0 (at ``w = 0`` the loss alone is easy; after a few passes the small learned pairwise terms
beside the coverage loss made HiGHS take 26-59 s). This trains ``instance-global-seg-cnn`` on the
first ``--frames`` training frames of a stored dataset at full resolution (one slack weight, a
few passes, in this process) and stores every coverage-loss oracle problem that took at least
``--min-seconds`` CPU s (arrays only): the tree, θ^r, θ^s, θ^p under that pass's ``w``, the
loss's overlap block (``iou``, ``θ``, candidate mask) and its constant, the optimum found and the
CPU seconds it took (HiGHS, the formulation of that commit).

    .venv/bin/python bench/make_tree_cut_oracles.py --store /work/bench5/out/datasets \\
        --dataset synthetic@1.0.0 --frames 6 --passes 4 --min-seconds 3

(The stored file: 6 frames of the benchmark dataset, C = 100, 4 passes; problems from the
second and the fourth pass, renamed by when they arose and their size.)
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    from nyud.baselines import registry
    from nyud.baselines.data import open_split
    from nyud.baselines.interface import parse_config
    from nyud.baselines.segmentation import global_cut
    from nyud.cli.common import store_root

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default="synthetic@1.0.0")
    ap.add_argument("--store", type=Path, default=None, help="dataset store (default: NYUD_HOME)")
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--passes", type=int, default=4)
    ap.add_argument("--slack-weight", default="100")
    ap.add_argument("--min-seconds", type=float, default=3.0)
    ap.add_argument("-o", "--output", type=Path,
                    default=Path(__file__).parent / "data" / "tree_cut_oracles.npz")
    args = ap.parse_args(argv)

    arrays: dict[str, np.ndarray] = {}
    calls = [0]
    solve = global_cut.TreeCutModel.loss_augmented

    def recorded(self, x, y_true, w):
        t0 = time.process_time()
        result = solve(self, x, y_true, w)
        seconds = time.process_time() - t0
        calls[0] += 1
        if y_true.loss == "coverage" and seconds >= args.min_seconds:
            problem, cov = self.problem(x, w), y_true.coverage
            mask = np.zeros(cov.iou.shape, dtype=bool)
            for g, cand in enumerate(cov.candidates):
                mask[g, cand] = True
            key = f"oracle{calls[0]:04d}-R{x.num_nodes}"
            arrays.update({f"{key}/parent": problem.parent.astype(np.int32),
                           f"{key}/region": problem.region_score, f"{key}/classes": problem.class_score,
                           f"{key}/edges": problem.edges.astype(np.int32), f"{key}/pair": problem.pair_score,
                           f"{key}/iou": cov.iou, f"{key}/theta": cov.theta, f"{key}/candidates": mask,
                           f"{key}/offset": np.float64(y_true.offset),
                           f"{key}/energy": np.float64(result.energy), f"{key}/cpu": np.float64(seconds)})
            print(f"{key}: {seconds:.2f} CPU s, {result.status}", flush=True)
        return result

    global_cut.TreeCutModel.loss_augmented = recorded
    cls = registry.get("instance-global-seg-cnn")
    name, _, version = args.dataset.partition("@")
    train = open_split(store_root(args), name, version, "train", "default")
    sets = [f"max_train_frames={args.frames}", f"slack_weights={args.slack_weight}",
            f"max_passes={args.passes}", "verbose=true"]
    cls(parse_config(cls.Config, sets)).train(train)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.output, **arrays)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
