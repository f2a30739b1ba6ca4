"""Gravity and room alignment: three dominant orthogonal directions, seeded by the accelerometer.

Thesis Figure 7.1: "we compute surface normals and align them to the room by finding three
dominant orthogonal directions". The up direction is refined from the accelerometer's gravity
as in Gupta et al. (CVPR 2013), which the NYU follow-up work uses. The seed is the accelerometer's
gravity from :mod:`nyud.capture.gravity`. With ``g`` the current
estimate, collect the normals nearly parallel (``N_par``, angle < t) and nearly perpendicular
(``N_perp``, angle within t of 90 degrees) to ``g`` and set::

    g <- argmin_{|g|=1}  sum_{n in N_perp} (n . g)^2  -  sum_{n in N_par} (n . g)^2
       = eigenvector of the smallest eigenvalue of  N_perp^T N_perp - N_par^T N_par

for a decreasing sequence of thresholds ``t``. The two horizontal axes are the dominant
direction of the horizontal components of the vertical surfaces' normals, found modulo 90
degrees (Manhattan world) with the angle-quadrupling trick: the mean of ``exp(4 i theta)``
points at ``4 theta_0``.

Room frame: ``x``, ``y`` horizontal (the two Manhattan directions), ``z`` up;
``p_room = rotation @ p_camera``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.camera import CameraParams
from nyud.records import AccelSample

#: the camera's up direction when the camera is level (camera y points down)
CAMERA_UP = np.array([0.0, -1.0, 0.0])


def gravity_seed(accel: AccelSample | None, camera: CameraParams | None = None, *,
                 max_tilt_deg: float = 60.0) -> tuple[np.ndarray, bool]:
    """Up direction in RGB-camera coordinates from the accelerometer, and whether it was used.

    The accelerometer's gravity comes from :mod:`nyud.capture.gravity` (its axis convention and
    the depth-to-RGB rotation of ``camera``; without ``camera`` the depth camera's frame is used,
    which differs from the RGB camera's by well under a degree on a Kinect).

    A missing or zero reading, or a seed tilted more than ``max_tilt_deg`` from the level
    camera's up (an implausible pose, or a different axis convention), falls back to the level
    camera's up ``(0, -1, 0)``; the normal-based refinement corrects moderate tilt either way.
    """
    from nyud.capture.gravity import down_in_depth_camera, down_in_rgb_camera

    if accel is None or (accel.x, accel.y, accel.z) == (0, 0, 0):
        return CAMERA_UP.copy(), False
    down = down_in_depth_camera(accel)
    if camera is not None:
        down = down_in_rgb_camera(down, camera)
    up = -down
    if up @ CAMERA_UP < np.cos(np.radians(max_tilt_deg)):
        return CAMERA_UP.copy(), False
    return up, True


@dataclass(frozen=True)
class RoomAlignment:
    """Result of :func:`align_to_room`.

    Attributes
    ----------
    rotation
        ``(3, 3)`` camera-to-room rotation; its rows are the room's x, y (horizontal) and z
        (up) axes in camera coordinates.
    seed
        The up direction the refinement started from (camera coordinates).
    seeded_by_accel
        Whether the seed came from the accelerometer.
    n_parallel, n_perpendicular
        Normals supporting the final up estimate (parallel / perpendicular to it).
    """

    rotation: np.ndarray
    seed: np.ndarray
    seeded_by_accel: bool
    n_parallel: int
    n_perpendicular: int

    @property
    def up(self) -> np.ndarray:
        return self.rotation[2]

    def to_room(self, vectors: np.ndarray) -> np.ndarray:
        """Rotate ``(..., 3)`` camera-frame vectors into the room frame."""
        return vectors @ self.rotation.T


def refine_up(normals: np.ndarray, seed: np.ndarray,
              thresholds_deg: tuple[float, ...] = (45.0, 30.0, 20.0, 15.0, 10.0, 5.0)) -> tuple[np.ndarray, int, int]:
    """Refine an up direction from unit normals ``(N, 3)`` (see the module docstring)."""
    g = seed / np.linalg.norm(seed)
    n_par = n_perp = 0
    for deg in thresholds_deg:
        c = normals @ g
        par = np.abs(c) > np.cos(np.radians(deg))
        perp = np.abs(c) < np.sin(np.radians(deg))
        if par.sum() + perp.sum() < 3:
            break
        a = normals[perp].T @ normals[perp] - normals[par].T @ normals[par]
        _, vectors = np.linalg.eigh(a)
        new = vectors[:, 0]
        g = new if new @ g >= 0 else -new
        n_par, n_perp = int(par.sum()), int(perp.sum())
    return g, n_par, n_perp


def horizontal_axes(normals: np.ndarray, up: np.ndarray, *, vertical_tol_deg: float = 20.0,
                    reference: np.ndarray | None = None) -> np.ndarray:
    """The dominant horizontal (Manhattan) x axis, given the up direction.

    ``reference`` (default: the camera x axis projected on the horizontal plane) picks, among the
    four equivalent Manhattan choices, the one closest to it, so the room frame is stable.
    """
    e1 = np.array([1.0, 0.0, 0.0]) if reference is None else np.asarray(reference, dtype=float)
    e1 = e1 - (e1 @ up) * up
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.array([0.0, 0.0, 1.0]) - up[2] * up
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    vertical = np.abs(normals @ up) < np.sin(np.radians(vertical_tol_deg))
    h = normals[vertical]
    theta0 = 0.0
    if len(h) >= 3:
        theta = np.arctan2(h @ e2, h @ e1)
        weight = np.hypot(h @ e1, h @ e2)
        for window in (None, 15.0, 7.5):
            if window is None:
                keep = np.ones(len(theta), bool)
            else:
                diff = np.angle(np.exp(4j * (theta - theta0))) / 4
                keep = np.abs(diff) < np.radians(window)
            if keep.sum() < 3:
                break
            z = np.sum(weight[keep] * np.exp(4j * theta[keep]))
            if abs(z) < 1e-9:
                break
            theta0 = float(np.angle(z) / 4)
    # the Manhattan choice of x closest to the reference e1 lies within 45 degrees: theta0 already is
    x = np.cos(theta0) * e1 + np.sin(theta0) * e2
    return x / np.linalg.norm(x)


def align_to_room(normals: np.ndarray, accel: AccelSample | None = None, *,
                  camera: CameraParams | None = None, max_normals: int = 20000,
                  rng: np.random.Generator | None = None) -> RoomAlignment:
    """Room alignment of a frame from its camera-frame normals (any shape ``(..., 3)``, NaN allowed).

    Parameters
    ----------
    normals
        Unit surface normals in camera coordinates.
    accel
        The frame's accelerometer sample (seed); ``None`` seeds with the level camera's up.
    camera
        Camera parameters (for the depth-to-RGB rotation of the accelerometer's gravity).
    max_normals
        Random subsample size used for the estimate (the estimate is a 3x3 eigenproblem; more
        normals add time, not accuracy).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    flat = normals.reshape(-1, 3)
    flat = flat[np.isfinite(flat).all(axis=1)]
    if len(flat) > max_normals:
        flat = flat[rng.choice(len(flat), max_normals, replace=False)]
    seed, used = gravity_seed(accel, camera)
    up, n_par, n_perp = refine_up(flat, seed) if len(flat) else (seed, 0, 0)
    x = horizontal_axes(flat, up)
    y = np.cross(up, x)
    rotation = np.stack([x, y, up])
    return RoomAlignment(rotation=rotation, seed=seed, seeded_by_accel=used,
                         n_parallel=n_par, n_perpendicular=n_perp)
