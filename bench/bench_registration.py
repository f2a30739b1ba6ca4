"""Speed of depth-to-RGB registration on the real NYU raw frame (target: < 0.1 s, one core).

Compared in the same run with the obvious implementation: the toolbox's steps written per pixel
in Python (``tests/test_registration.py``'s transcription, projection + z-buffer part only,
on the library's undistorted depth).

Run: ``.venv/bin/python -m pytest -q bench/bench_registration.py --benchmark-only``
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from nyud.camera import CameraParams
from nyud.capture import registration as reg

ANCHORS = Path(__file__).resolve().parents[2] / "shared" / "anchors" / "nyu" / "open3d"


@pytest.fixture(scope="module")
def frame():
    raw = np.frombuffer((ANCHORS / "NYU_depth.pgm").read_bytes()[17:], "<u2").reshape(480, 640)
    rgb = np.frombuffer((ANCHORS / "NYU_color.ppm").read_bytes()[15:], np.uint8).reshape(480, 640, 3)
    return raw, rgb


def _per_pixel_projection(metres, cam):
    height, width = metres.shape
    R, T = cam.rotation.tolist(), cam.translation.tolist()
    kd, kr = cam.depth, cam.rgb
    writes = []
    rows = metres.tolist()
    for j in range(width):
        for i in range(height):
            z = rows[i][j]
            xw = ((j + 1) - kd.cx) * z / kd.fx
            yw = ((i + 1) - kd.cy) * z / kd.fy
            p = [R[a][0] * xw + R[a][1] * yw + R[a][2] * z + T[a] for a in range(3)]
            xp = math.floor(p[0] * kr.fx / p[2] + kr.cx + 0.5)
            yp = math.floor(p[1] * kr.fy / p[2] + kr.cy + 0.5)
            if 0 < xp < width and 0 < yp < height:
                writes.append((-z, yp, xp))
    out = np.zeros((height, width))
    for neg_z, yp, xp in sorted(writes, key=lambda w: w[0]):
        out[yp - 1, xp - 1] = -neg_z
    return out


def test_register_one_frame(benchmark, frame):
    raw, rgb = frame
    cam = CameraParams.nyu_v2()
    reg.register_depth_to_rgb(raw, rgb, cam)  # warm the per-camera undistortion maps
    with threadpool_limits(1):
        result = benchmark(reg.register_depth_to_rgb, raw, rgb, cam)
    assert np.isfinite(result.depth).mean() > 0.7


def test_projection_per_pixel_python(benchmark, frame):
    raw, _ = frame
    cam = CameraParams.nyu_v2()
    noise = reg.depth_noise_mask(raw, cam.depth)
    metres = reg.raw_to_metres_toolbox(reg.undistort_raw_depth(raw, cam.depth, noise), cam)
    out = benchmark.pedantic(_per_pixel_projection, args=(metres, cam), rounds=1, iterations=1)
    assert (out > 0).mean() > 0.7
