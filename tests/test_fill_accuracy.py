"""Accuracy ordering of the fills on held-out frames with exact truth and structured holes.

A regression guard, not the report (that is ``bench/bench_fill_accuracy.py``): the frames come
from the benchmark's generator (ray-cast box rooms with projector shadows, drop-outs, edge
flicker and speckle) at 240 x 320, seeds 100-102 - neither the benchmark's frames (seeds 0-5)
nor the frames the default-mode parameters were chosen on (seeds 200-205, docs).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

_BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_fill_accuracy.py"
BASELINES = ("nearest (baseline)", "inpaint Telea (baseline)", "inpaint NS (baseline)")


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


@pytest.mark.parametrize("method", ["colorization (default)", "cross-bf (default)"])
def test_default_mode_beats_every_baseline_on_both_metrics(table, method):
    ours = table[method]
    for base in BASELINES:
        assert ours["rmse_m"] < table[base]["rmse_m"], (method, base, ours, table[base])
        assert ours["abs_rel"] < table[base]["abs_rel"], (method, base, ours, table[base])


def test_toolbox_colorization_beats_every_baseline_on_both_metrics(table):
    ours = table["colorization (toolbox)"]
    for base in BASELINES:
        assert ours["rmse_m"] < table[base]["rmse_m"], base
        assert ours["abs_rel"] < table[base]["abs_rel"], base


def test_toolbox_cross_bf_beats_every_baseline_on_rmse(table):
    # on mean abs. rel. error the toolbox filter does not beat nearest-valid: its finest scale
    # (sigma_s 12 over an 11 x 11 window, sigma_r 0.2 on gray) averages across depth edges
    ours = table["cross-bf (toolbox)"]
    for base in BASELINES:
        assert ours["rmse_m"] < table[base]["rmse_m"], base


def test_default_cross_bf_is_more_accurate_than_the_toolbox_filter(table):
    ours, toolbox = table["cross-bf (default)"], table["cross-bf (toolbox)"]
    assert ours["rmse_m"] < toolbox["rmse_m"] and ours["abs_rel"] < toolbox["abs_rel"]
