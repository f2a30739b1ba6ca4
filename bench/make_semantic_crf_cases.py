"""Write ``bench/data/semantic_crf_cases.npz``: real chapter-4 CRF energies for ``bench_semantic.py``.

A trained RGBD-SIFT + 3D priors model (``nyud baseline fit semantic-rgbd-sift-3d-prior-crf ...``,
e.g. ``$DEMO/models/semantic/semantic-rgbd-sift-3d-prior-crf.random_00.zip``) is applied to test
frames of a stored dataset. Per frame, arrays only: the frame's ``rgb`` (uint8) and ``depth``
(uint16 mm, 0 = none; filled depth when the dataset has it), the S_RGBD ``superpixels``, the
network's superpixel class probabilities ``appearance`` (S, C) and the 3D prior's ``prior`` table
and per-pixel ``bins``. The benchmark rebuilds the unary of eq. 4.2 from them,
``phi = -log(max(appearance[superpixels] * prior[bins], 1e-12))`` (as the model's ``unary``), and
the eq. 4.5 edge weights of every variant from ``rgb``, ``depth`` (metres) and ``superpixels``.

    NYUD_HOME=DATASETS .venv/bin/python bench/make_semantic_crf_cases.py MODEL.zip \\
        --dataset synthetic@1.0.0 --split-set random_00 --frames 2 --cache CACHE
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    from nyud.baselines import artifacts
    from nyud.baselines.data import open_split
    from nyud.baselines.geometry.pointcloud import frame_depth
    from nyud.cli.common import parse_dataset_ref, store_root
    from nyud.io import atomic_write_bytes, npz_bytes

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("--dataset", default="synthetic@1.0.0")
    ap.add_argument("--store", type=Path, default=None, help="dataset store (default: NYUD_HOME)")
    ap.add_argument("--split-set", default="random_00")
    ap.add_argument("--frames", type=int, default=2, help="test frames, evenly spaced")
    ap.add_argument("--cache", type=Path, default=None, help="the model's feature cache (optional)")
    ap.add_argument("-o", "--output", type=Path, default=Path(__file__).parent / "data" / "semantic_crf_cases.npz")
    args = ap.parse_args(argv)

    baseline = artifacts.load(args.model)
    if baseline.config.prior != "3d":
        raise SystemExit(f"{args.model}: expected an RGBD-SIFT + 3D priors model, got prior={baseline.config.prior}")
    if args.cache is not None:
        baseline.cache = type("Cache", (), {"directory": args.cache})()
    ref = parse_dataset_ref(args.dataset)
    test = open_split(store_root(args), ref.name, ref.version, "test", args.split_set)
    ids = list(test.frame_ids)
    chosen = [ids[int(k)] for k in np.linspace(0, len(ids) - 1, args.frames).round()]
    model, out, names = baseline.model_, {}, []
    for k, frame_id in enumerate(chosen):
        sample = test.load(frame_id)
        parts = baseline.features(sample.frame, test.camera)
        depth = frame_depth(sample.frame)
        out[f"{k}/rgb"] = np.ascontiguousarray(sample.frame.rgb, np.uint8)
        out[f"{k}/depth"] = np.where(np.isfinite(depth), np.round(np.nan_to_num(depth) * 1000), 0).astype(np.uint16)
        out[f"{k}/superpixels"] = parts.superpixels.astype(np.int32)
        out[f"{k}/appearance"] = model.appearance_.predict_proba(model.superpixel_features(parts).astype(np.float32))
        out[f"{k}/bins"] = parts.prior_bins.astype(np.int32)
        names.append(str(frame_id))
        print(f"{frame_id}: {parts.superpixels.shape}, {out[f'{k}/appearance'].shape[0]} superpixels")
    out["prior"] = model.prior_
    out["frame_ids"] = np.array(names)
    out["source"] = np.array(f"{args.model.name} on {args.dataset} {args.split_set} test")
    atomic_write_bytes(args.output, npz_bytes(out, compresslevel=9))
    print(f"wrote {args.output} ({args.output.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
