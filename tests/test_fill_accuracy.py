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

from nyud.capture import fill

_BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_fill_accuracy.py"
BASELINES = ("nearest (baseline)", "inpaint Telea (baseline)", "inpaint NS (baseline)")


def _bench():
    spec = importlib.util.spec_from_file_location("bench_fill_accuracy", _BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


@pytest.fixture(scope="module")
def guard_frames():
    bench = _bench()
    frames = [bench.make_structured_frame(seed, 240, 320) for seed in (100, 101, 102)]
    kinds = set().union(*(np.unique(kind).tolist() for *_, kind in frames))
    assert {1, 2, 3, 4} <= kinds  # every kind of structured hole is present
    return bench, frames


@pytest.fixture(scope="module")
def table(guard_frames):
    bench, frames = guard_frames
    return bench.evaluate([(rgb, depth, truth, np.ones(depth.shape, bool)) for rgb, depth, truth, _ in frames])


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


def _fills_without_shadow_rule(rgb, depth):
    """The default-mode fills with the projector-shadow rule switched off."""
    from nyud.capture.fill_colorization import colorize_depth, colour_neighbour_weights, rgb2gray
    from nyud.capture.fill_cross_bf import refined_fill

    missing = ~np.isfinite(depth)
    rgb01 = rgb / 255.0
    col = colorize_depth(rgb2gray(rgb01), np.where(missing, 0.0, depth.astype(np.float64)), ~missing, 1.0,
                         colour_neighbour_weights(rgb01)[0])
    cbf, _ = refined_fill(np.where(missing, 0, depth).astype(np.float32),
                          (rgb.astype(np.float32) / 255).transpose(2, 0, 1), missing)
    return {"colorization": col, "cross-bf": fill.fill_nearest(cbf)}


@pytest.mark.parametrize("method", ["colorization", "cross-bf"])
def test_shadow_rule_reduces_the_error_in_projector_shadows(guard_frames, method):
    # kind 1 = the generator's projector shadows (exact occlusion test towards the projector)
    _, frames = guard_frames
    err_rule = err_plain = 0.0
    for rgb, depth, truth, kind in frames:
        shadow = kind == 1
        ruled = fill.fill_depth(rgb, depth, method, "default").depth
        plain = _fills_without_shadow_rule(rgb, depth)[method]
        err_rule += float(np.sum(np.abs(ruled - truth)[shadow] / truth[shadow]))
        err_plain += float(np.sum(np.abs(plain - truth)[shadow] / truth[shadow]))
    assert err_rule < 0.95 * err_plain, (err_rule, err_plain)
