"""Speed and memory of the depth fills at 640 x 480 on one core (docs/registration-and-filling.md).

Targets: colorization < 1 s, cross-bilateral < 0.1 s per frame, peak memory < 1 GB. Input: the
real NYU raw frame registered to its RGB (27 % missing incl. the border outside the projection).
Compared in the same run with the obvious implementations: one SuperLU solve of the whole
colorization system (what MATLAB's backslash does), and the cross-bilateral filter evaluated
with ``cbf.cpp``'s per-offset column-major index checks (``_filter_scale_exact``) at every scale.
Peak memory is the peak resident set size (``VmHWM``) of a fresh process that loads and
registers the frame and does one fill.

Run: ``.venv/bin/python -m pytest -q bench/bench_fill.py --benchmark-only -s``
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from nyud.capture import fill, fill_colorization, fill_cross_bf
from nyud.capture.registration import register_depth_to_rgb

ANCHORS = Path(__file__).resolve().parents[2] / "shared" / "anchors" / "nyu" / "open3d"


def _load():
    raw = np.frombuffer((ANCHORS / "NYU_depth.pgm").read_bytes()[17:], "<u2").reshape(480, 640)
    rgb = np.frombuffer((ANCHORS / "NYU_color.ppm").read_bytes()[15:], np.uint8).reshape(480, 640, 3)
    reg = register_depth_to_rgb(raw, rgb)
    return reg.rgb, reg.depth


@pytest.fixture(scope="module")
def frame():
    return _load()


@pytest.mark.parametrize("mode", ["toolbox", "default"])
def test_colorization(benchmark, frame, mode):
    rgb, depth = frame
    with threadpool_limits(1):
        out = benchmark.pedantic(fill.fill_depth_colorization, args=(rgb, depth), kwargs={"mode": mode},
                                 rounds=3, iterations=1)
    assert np.isfinite(out).all()


def test_colorization_direct_superlu(benchmark, frame):
    """The obvious solver: SuperLU on the whole system (same matrix)."""
    import scipy.sparse.linalg as spla

    rgb, depth = frame
    known = np.isfinite(depth) & (depth != 10)
    gray = fill_colorization.rgb2gray(rgb / 255.0)
    scale = float(depth[known].max())

    def direct():
        matrix, b = fill_colorization.colorization_system(gray, known, np.where(known, depth, 0) / scale)
        return spla.spsolve(matrix.tocsc(), b, permc_spec="MMD_AT_PLUS_A") * scale

    with threadpool_limits(1):
        out = benchmark.pedantic(direct, rounds=1, iterations=1)
    ours = fill.fill_depth_colorization(rgb, depth)
    assert np.abs(out.reshape(depth.shape) - ours).max() < 1e-3


@pytest.mark.parametrize("mode", ["toolbox", "default"])
def test_cross_bf(benchmark, frame, mode):
    rgb, depth = frame
    with threadpool_limits(1):
        out = benchmark.pedantic(fill.fill_depth_cross_bf, args=(rgb, depth), kwargs={"mode": mode},
                                 rounds=5, iterations=1)
    assert np.isfinite(out).mean() > 0.9


def test_cross_bf_index_checked(benchmark, frame, monkeypatch):
    """The same filter with cbf.cpp's per-offset index arithmetic at every scale."""
    rgb, depth = frame
    monkeypatch.setattr(fill_cross_bf, "_filter_scale_fast", fill_cross_bf._filter_scale_exact)
    with threadpool_limits(1):
        benchmark.pedantic(fill.fill_depth_cross_bf, args=(rgb, depth), rounds=1, iterations=1)


_MEMORY_SCRIPT = """
import json, sys
sys.path.insert(0, {bench!r})
from bench_fill import _load
from nyud.capture import fill


def hwm_mb():  # peak resident set of this process (ru_maxrss would include the parent's)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024


rgb, depth = _load()
before = hwm_mb()
fill.fill_depth(rgb, depth, method={method!r}, mode={mode!r})
print(json.dumps({{"before_mb": before, "peak_mb": hwm_mb()}}))
"""


@pytest.mark.parametrize("mode", ["toolbox", "default"])
@pytest.mark.parametrize("method", ["colorization", "cross-bf"])
def test_peak_memory(benchmark, method, mode):
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    script = _MEMORY_SCRIPT.format(bench=str(Path(__file__).parent), method=method, mode=mode)

    def run():
        done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, check=True)
        return json.loads(done.stdout.strip().splitlines()[-1])

    usage = benchmark.pedantic(run, rounds=1, iterations=1)
    benchmark.extra_info.update(usage)
    print(f"\n{method} ({mode}): peak RSS {usage['peak_mb']:.0f} MB (process before the fill: {usage['before_mb']:.0f} MB)")
    assert usage["peak_mb"] > 0
