"""Compiling the render kernels once, shared between the worker processes of one machine.

The ray caster, the shadow pre-filter, the shading and the camera response are numba kernels
compiled with ``cache=True``: the first process that calls one compiles it (seconds of CPU) and
writes the machine code to numba's own cache beside the module (``nyud/synth/__pycache__``;
numba falls back to its per-user cache directory where that is not writable), and later
processes load it from there instead (numba checks the source file's timestamp and size). On a
fresh clone the cache is empty, so the dask workers of ``nyud synth``, which all start their
first scene at once, would each compile every kernel.

:func:`warm` compiles them in ``GROUPS``, each group under a file lock, starting with a different
group in each worker (the group of its first scene's index): N workers then compile N groups at
the same time, and each loads the groups the others compiled from the cache rather than
compiling them again. Every group runs the real code path (:meth:`SceneRenderer.cast`,
:func:`raw_depth`, :func:`shade`, :func:`rgb_image`) on a two-box scene and a 24 x 32 ray grid,
so that the kernels are compiled for exactly the argument types of a real frame (one
specialisation each). The lock files hold nothing (no code is read from them).
"""

from __future__ import annotations

import functools
import os
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from nyud.io import exclusive_lock

#: the kernel groups, in the order one process compiles them (:func:`warm` rotates it)
GROUPS = ("cast", "depth", "colour")


@functools.lru_cache(maxsize=1)
def _tiny_capture():
    """A renderer of a small box in front of a wall, a 24 x 32 camera grid (z = 1) at the origin
    looking along +z, and the projector 7.5 cm to its right."""
    from nyud.synth.geometry import Box
    from nyud.synth.render import SceneRenderer
    from nyud.synth.scene import Light, Material

    objects = [SimpleNamespace(object_id=1, parts=[Box((0.0, 0.0, 5.0), (6.0, 6.0, 0.2))],
                               material=Material((0.6, 0.6, 0.6), (0.4, 0.4, 0.4), "planks", specular=0.6)),
               SimpleNamespace(object_id=2, parts=[Box((0.0, 0.0, 2.0), (0.3, 0.3, 0.3))],
                               material=Material((0.3, 0.2, 0.1)))]
    scene = SimpleNamespace(objects=objects, light=Light((0.0, -2.0, 1.0), (1.0, 1.0, 1.0), 2.0, 0.2))
    u, v = np.meshgrid(np.linspace(-0.4, 0.4, 32), np.linspace(-0.3, 0.3, 24))
    rays = np.ascontiguousarray(np.stack([u, v, np.ones_like(u)], axis=-1), np.float32)
    return SceneRenderer(scene, caster="grid"), SceneRenderer(scene, caster="embree"), rays


def _run_group(name: str) -> None:
    from nyud.synth.render import shade
    from nyud.synth.sensor import raw_depth, rgb_image

    grid, embree, rays = _tiny_capture()
    rng = np.random.default_rng(0)
    if name == "cast":
        grid.cast(rays, np.eye(3), np.zeros(3))
        return
    # the other groups start from Embree's hits (the same arrays' types), not needing "cast"
    hits = embree.cast(rays, np.eye(3), np.zeros(3))
    if name == "depth":
        raw_depth(embree, hits, np.array([0.075, 0.0, 0.0]), rng)
    else:
        rgb_image(shade(embree, hits), rng, blur=(3.0, 1.0))


def _locked(name: str):
    """An exclusive ``flock`` on ``<tmp>/nyud-kernels-<uid>/<name>.lock`` (waits for it; no lock
    where the platform has none)."""
    folder = Path(tempfile.gettempdir()) / f"nyud-kernels-{os.getuid()}"
    folder.mkdir(mode=0o700, exist_ok=True)
    return exclusive_lock(folder / f"{name}.lock")


_WARM: set[str] = set()


def warm(first: int = 0) -> None:
    """Compile (or load from numba's cache) every render kernel in this process, the groups in
    the order ``GROUPS`` rotated to start at ``first % len(GROUPS)``; once per process."""
    for k in range(len(GROUPS)):
        name = GROUPS[(first + k) % len(GROUPS)]
        if name in _WARM:
            continue
        with _locked(name):
            _run_group(name)
        _WARM.add(name)
