"""The Figure 8.4 shape set, the in-painting baselines, parabola fitting and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nyud.baselines.extent.edge_groups import EdgeGroupConfig, detect_parabolas
from nyud.baselines.extent.inpainting import inpaint_graph_cut, inpaint_patch
from nyud.baselines.extent.shape_benchmark import run_benchmark
from nyud.baselines.inference.grid import grid_edges
from nyud.cli import main
from nyud.metrics.extent import BoundaryBandAccumulator
from nyud.synth.shapes import (
    PROTOTYPES,
    TEST_SHAPES,
    TRAIN_SHAPES,
    read_shape_set,
    shape_set,
    write_shape_set,
)


def test_sixteen_prototypes_split_eight_eight():
    assert len(PROTOTYPES) == 16
    assert len(TRAIN_SHAPES) == len(TEST_SHAPES) == 8
    assert not set(TRAIN_SHAPES) & set(TEST_SHAPES)


def test_shape_set_is_reproducible_and_occluded_on_the_boundary():
    a, b = shape_set(seed=3, per_shape=2), shape_set(seed=3, per_shape=2)
    assert len(a) == 32 and [im.name for im in a[:2]] == [TRAIN_SHAPES[0]] * 2
    for x, y in zip(a, b):
        assert np.array_equal(x.observed, y.observed) and np.array_equal(x.truth, y.truth)
    for im in a:
        known = im.observed >= 0
        # observed pixels agree with the truth, and some of the outline is hidden
        assert np.array_equal(im.observed[known] == 1, im.truth[known])
        assert (im.observed == -1).any() and im.truth.any()


def test_written_shape_set_reads_back(tmp_path):
    write_shape_set(tmp_path, seed=1, per_shape=1, size=64)
    back = read_shape_set(tmp_path)
    direct = shape_set(seed=1, per_shape=1, size=64)
    assert len(back) == 16
    for x, y in zip(back, direct):
        assert np.array_equal(x.observed, y.observed) and np.array_equal(x.truth, y.truth)


def test_broken_shape_set_names_the_file(tmp_path, capsys):
    write_shape_set(tmp_path / "s", seed=1, per_shape=1, size=64)
    meta = json.loads((tmp_path / "s" / "shapes.json").read_text())
    first = meta["images"][0]
    (tmp_path / "s" / first["split"] / f"{first['stem']}.png").write_bytes(b"not a png")
    assert main(["shapes-benchmark", str(tmp_path / "s"), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"{first['stem']}.png" in err and "Traceback" not in err


def test_inpainting_keeps_every_observed_pixel():
    im = shape_set(seed=0, per_shape=1, size=64)[0]
    known = im.observed >= 0
    for out in (inpaint_graph_cut(im.observed, connectivity=4),
                inpaint_graph_cut(im.observed, connectivity=8),
                inpaint_patch(im.observed, patch=7)):
        assert out.dtype == bool and out.shape == im.truth.shape
        assert np.array_equal(out[known], im.observed[known] == 1)


def test_patch_inpainting_continues_a_stripe_pattern():
    """Exemplar copying continues a periodic texture that no smoothness prior would."""
    y = np.zeros((40, 40), np.int8)
    y[:, ::4] = 1
    y[:, 1::4] = 1
    y[15:25, 15:25] = -1
    out = inpaint_patch(y, patch=9)
    truth = np.zeros((40, 40), bool)
    truth[:, ::4] = truth[:, 1::4] = True
    assert np.array_equal(out, truth)


def test_parabola_fitting_recovers_a_planted_parabola():
    """A disc-like cap y = 0.02 (x - 40)^2 + 20 with its apex hidden is bridged by a parabola."""
    size = 80
    rows, cols = np.mgrid[:size, :size]
    curve = 0.02 * (cols - 40.0) ** 2 + 20.0
    truth = rows >= curve
    y = truth.astype(np.int8)
    y[10:32, 30:51] = -1  # hide the apex
    edges = grid_edges(y.shape)
    groups = detect_parabolas(y, edges, EdgeGroupConfig(min_votes=5))
    assert groups
    cut = edges.cut(truth)
    hidden = (y.reshape(-1)[edges.i] == -1) | (y.reshape(-1)[edges.j] == -1)
    # the best group runs along the true curve through the hidden part
    best = max(groups, key=lambda g: int((cut[g] & hidden[g]).sum()))
    true_hidden = int((cut & hidden).sum())
    assert (cut[best] & hidden[best]).sum() >= 0.7 * true_hidden


def test_benchmark_tunes_on_train_and_scores_test():
    """The chosen parameters minimise the training error; test errors are the direct pooled ones."""
    images = shape_set(seed=0, per_shape=1, size=48)
    grid = {"graph-cut-4": {"bias": (1e-6, 0.3)}}
    (result,) = run_benchmark(images, grids=grid, widths=(1, 4))

    def pooled(split, bias):
        acc = BoundaryBandAccumulator((1, 4))
        for im in images:
            if im.split == split:
                acc.update(inpaint_graph_cut(im.observed, connectivity=4, bias=bias), im.truth)
        return {1: acc.errors[0] / acc.sizes[0], 4: acc.errors[1] / acc.sizes[1]}

    train = {b: pooled("train", b) for b in (1e-6, 0.3)}
    best = min((1e-6, 0.3), key=lambda b: np.mean(list(train[b].values())))
    assert result.params == {"bias": best}
    assert result.train_error == pytest.approx(train[best])
    assert result.test_error == pytest.approx(pooled("test", best))
    assert [g["params"]["bias"] for g in result.grid] == [1e-6, 0.3]


@pytest.mark.slow
def test_cli_synth_and_benchmark(tmp_path, capsys):
    shapes = tmp_path / "shapes"
    assert main(["synth-shapes", "-o", str(shapes), "--per-shape", "1", "--size", "48"]) == 0
    assert main(["synth-shapes", "-o", str(shapes)]) == 2  # not empty: refused
    assert main(["shapes-benchmark", str(shapes), "-o", str(tmp_path / "r"), "--protocol", "demo"]) == 0
    report = json.loads((tmp_path / "r" / "figure-8.4.json").read_text())
    assert [m["method"] for m in report["methods"]] == ["graph-cut-4", "graph-cut-8", "patch", "ccrf"]
    assert "reduced" in report["protocol"]
    assert (tmp_path / "r" / "figure-8.4.png").stat().st_size > 1000
