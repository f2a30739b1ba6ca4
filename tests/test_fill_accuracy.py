"""Accuracy ordering of the fills on held-out frames with exact truth and structured holes.

The frames come from ``bench/bench_fill_accuracy.py`` (ray-cast box rooms with projector
shadows, drop-outs, edge flicker and speckle); seeds 100-102 are not the benchmark's.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

_BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_fill_accuracy.py"


@pytest.fixture(scope="module")
def table():
    spec = importlib.util.spec_from_file_location("bench_fill_accuracy", _BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    frames, kinds = [], set()
    for seed in (100, 101, 102):
        rgb, depth, truth, kind = bench.make_structured_frame(seed, 240, 320)
        kinds |= set(np.unique(kind).tolist())
        frames.append((rgb, depth, truth, np.ones(depth.shape, bool)))
    assert {1, 2, 3, 4} <= kinds  # every kind of structured hole is present
    return bench.evaluate(frames)


BASELINES = ("nearest (baseline)", "inpaint Telea (baseline)", "inpaint NS (baseline)")


@pytest.mark.slow
def test_colorization_beats_every_baseline_on_both_metrics(table):
    for mode in ("toolbox", "default"):
        ours = table[f"colorization ({mode})"]
        for base in BASELINES:
            assert ours["rmse_m"] < table[base]["rmse_m"], base
            assert ours["abs_rel"] < table[base]["abs_rel"], base


@pytest.mark.slow
def test_cross_bf_beats_every_baseline_on_rmse(table):
    # on mean abs. rel. error it does not beat nearest-valid here: its finest scale
    # (sigma_s 12 over an 11 x 11 window) averages across depth edges (see the docs)
    for mode in ("toolbox", "default"):
        ours = table[f"cross-bf ({mode})"]
        for base in BASELINES:
            assert ours["rmse_m"] < table[base]["rmse_m"], base
