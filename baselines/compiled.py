"""When the baselines' numba kernels run: after a warm-up, or once numba is loaded anyway.

The kernels (:mod:`nyud.baselines.features._kernels`, :mod:`nyud.baselines.geometry._kernels`)
are equal bit for bit to the NumPy forms they replace (tested), so which one runs never changes a
result; only the cost differs. Loading numba and the cached kernels costs about 1.2 s of CPU per
process (measured: import 0.5 s, first dispatch 0.7 s), while the kernels save ~50 ms per
640 x 480 frame. So a process extracts its first :data:`WARMUP_PIXELS` pixels (~30 frames) with
NumPy and loads the kernels after that; one that has numba loaded already (or calls
:func:`enable`, as the speed benchmarks do: they measure the steady state of a long extraction)
uses them at once. A demo stage's few frames per worker then never pay the load; the benchmark
preset's hundreds do, once.
"""

from __future__ import annotations

import importlib
import sys
from functools import cache

#: pixels a process processes with NumPy before it loads the kernels (~30 frames of 640 x 480)
WARMUP_PIXELS = 30 * 640 * 480
_seen = 0


@cache
def _load(module: str):
    try:
        return importlib.import_module(module)
    except ImportError:  # pragma: no cover - numba is a dependency; this keeps the NumPy forms working
        return None


def kernels(module: str, pixels: int = 0):
    """The kernel module ``module`` (e.g. ``"nyud.baselines.features._kernels"``), or ``None``
    while the process is warming up (``pixels``: the pixels this call processes, counted towards
    :data:`WARMUP_PIXELS`) or without numba."""
    global _seen
    if _seen < WARMUP_PIXELS and "numba" not in sys.modules:
        _seen += pixels
        return None
    return _load(module)


def enable() -> None:
    """Use the kernels from now on in this process (ends the warm-up)."""
    global _seen
    _seen = WARMUP_PIXELS
