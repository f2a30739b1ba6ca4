"""Gravity direction, pitch and roll from the Kinect accelerometer (thesis 3.2.1, 4.2 footnote 1).

The Kinect's KXSD9 accelerometer sits in the sensor head (it tilts with the motor), so a still
reading is the reaction to gravity expressed in the head's axes: ``f = -g`` in units of
``ACCEL_COUNTS_PER_G = 819`` counts per g (libfreenect). The NYU pre-processing corrects pitch
and roll with it ("assisted by the pitch and roll correction made in pre-processing", thesis
section 4.2), and the 3-D features and location priors use the gravity-aligned frame.

Conventions
-----------
Camera frames (depth and RGB) are the usual computer-vision ones: ``x`` right, ``y`` down,
``z`` forward along the optical axis.

**Accelerometer axes (an assumption - no real ``a-*.dump`` sample is available to check it,
nyu-formats.md section 14):** ``+x`` = camera right, ``+y`` = camera *up*, ``+z`` = camera
*backward* (out of the lens, towards the operator); right-handed. A level, still Kinect thus
reads about ``(0, +819, 0)``; pitching the nose up makes ``z`` negative; rolling clockwise (as
seen from behind the Kinect) makes ``x`` negative (the right side dips, so "up" leans left). In camera axes that is the fixed matrix
:data:`ACCEL_TO_DEPTH_CAMERA` ``= diag(1, -1, -1)``; pass ``axes=`` to use another mounting.

Pitch and roll (radians) describe the camera relative to a *level frame* ``L`` with the same
heading (``y_L`` along gravity, ``z_L`` horizontal): the camera is ``L`` rotated by ``pitch``
about ``x`` (positive = looking up), then by ``roll`` about its own ``z``
(positive = clockwise as seen from behind). Hence, with ``R_x``, ``R_z`` the right-handed
rotations about those axes,

.. math::

   A = R_x(\\theta)\\,R_z(\\varphi), \\qquad
   g_{cam} = A^\\top e_y = (\\sin\\varphi\\cos\\theta,\\ \\cos\\varphi\\cos\\theta,\\ -\\sin\\theta),

   \\theta = \\operatorname{atan2}(-g_z, \\sqrt{g_x^2 + g_y^2}), \\qquad
   \\varphi = \\operatorname{atan2}(g_x, g_y).

``A`` (:func:`gravity_alignment`) maps camera coordinates to level coordinates:
``A @ g_cam = (0, 1, 0)``, so after ``P_L = A @ P_cam`` the height above the floor is
``-y_L`` up to a constant.

The RGB camera's gravity is ``R g_depth`` with the depth-to-RGB rotation of
:class:`~nyud.camera.CameraParams`; the NYU rotation is ``inv(-M')`` with det -1 (a reflection
composed with a rotation, nyu-formats.md section 2), so its proper part ``-R`` is used whenever
``det R < 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.camera import CameraParams
from nyud.errors import ValidationError
from nyud.records import ACCEL_COUNTS_PER_G, AccelSample

#: accelerometer axes -> depth-camera axes (x right, y down, z forward); see the module docstring
ACCEL_TO_DEPTH_CAMERA = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Gravity:
    """Gravity of one frame.

    Attributes
    ----------
    pitch, roll
        Radians (module docstring conventions).
    down_depth, down_rgb
        Unit gravity ("down") vectors in the depth and RGB camera frames.
    alignment_depth, alignment_rgb
        Rotations ``A`` with ``A @ down = (0, 1, 0)`` (camera -> level frame, same heading).
    magnitude_g
        Norm of the reading in g (about 1 when the camera is still).
    """

    pitch: float
    roll: float
    down_depth: np.ndarray
    down_rgb: np.ndarray
    alignment_depth: np.ndarray
    alignment_rgb: np.ndarray
    magnitude_g: float


def reading_in_g(sample: AccelSample) -> np.ndarray:
    """The raw counts divided by ``ACCEL_COUNTS_PER_G`` (accelerometer axes, units of g)."""
    return np.array([sample.x, sample.y, sample.z], dtype=np.float64) / ACCEL_COUNTS_PER_G


def down_in_depth_camera(sample: AccelSample, axes: np.ndarray = ACCEL_TO_DEPTH_CAMERA) -> np.ndarray:
    """Unit gravity vector in the depth camera frame: ``-normalise(axes @ reading)``."""
    force = np.asarray(axes, dtype=np.float64) @ reading_in_g(sample)
    norm = float(np.linalg.norm(force))
    if norm == 0.0:
        raise ValidationError("accelerometer reading is zero; no gravity direction", field="accel",
                              expected="a non-zero (x, y, z)", got=(sample.x, sample.y, sample.z))
    return -force / norm


def proper_rotation(rotation: np.ndarray) -> np.ndarray:
    """``rotation`` if ``det > 0``, else ``-rotation`` (the NYU matrix has det -1)."""
    rotation = np.asarray(rotation, dtype=np.float64)
    return rotation if np.linalg.det(rotation) > 0 else -rotation


def down_in_rgb_camera(down_depth: np.ndarray, camera: CameraParams) -> np.ndarray:
    """Gravity in the RGB camera frame: the proper depth-to-RGB rotation applied to it."""
    down = proper_rotation(camera.rotation) @ np.asarray(down_depth, dtype=np.float64)
    return down / np.linalg.norm(down)


def pitch_roll(down: np.ndarray) -> tuple[float, float]:
    """Pitch and roll (radians) of a camera whose gravity vector is ``down``."""
    gx, gy, gz = (float(v) for v in np.asarray(down, dtype=np.float64))
    return float(np.arctan2(-gz, np.hypot(gx, gy))), float(np.arctan2(gx, gy))


def down_from_pitch_roll(pitch: float, roll: float) -> np.ndarray:
    """Unit gravity vector of a camera with the given pitch and roll (inverse of :func:`pitch_roll`)."""
    return np.array([np.sin(roll) * np.cos(pitch), np.cos(roll) * np.cos(pitch), -np.sin(pitch)])


def rotation_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def gravity_alignment(down: np.ndarray) -> np.ndarray:
    """The rotation ``A = R_x(pitch) R_z(roll)`` taking camera coordinates to the level frame.

    ``A @ down == (0, 1, 0)``; the camera's heading is kept (no rotation about gravity).
    """
    pitch, roll = pitch_roll(down)
    return rotation_x(pitch) @ rotation_z(roll)


def estimate_gravity(sample: AccelSample, camera: CameraParams | None = None,
                     axes: np.ndarray = ACCEL_TO_DEPTH_CAMERA) -> Gravity:
    """Pitch, roll, gravity vectors and alignment rotations of one accelerometer sample.

    Pitch and roll are those of the depth camera (the accelerometer is referred to it).
    """
    camera = CameraParams.nyu_v2() if camera is None else camera
    down_d = down_in_depth_camera(sample, axes)
    down_r = down_in_rgb_camera(down_d, camera)
    pitch, roll = pitch_roll(down_d)
    return Gravity(pitch=pitch, roll=roll, down_depth=down_d, down_rgb=down_r,
                   alignment_depth=gravity_alignment(down_d), alignment_rgb=gravity_alignment(down_r),
                   magnitude_g=float(np.linalg.norm(reading_in_g(sample))))


def accel_sample_for(down_depth: np.ndarray, *, magnitude_g: float = 1.0, tilt_angle: int = 0,
                     tilt_status: int = 0, axes: np.ndarray = ACCEL_TO_DEPTH_CAMERA) -> AccelSample:
    """The (rounded) accelerometer sample a still Kinect with this depth-camera gravity reads.

    The inverse of :func:`down_in_depth_camera` up to count rounding; for synthetic captures.
    """
    down = np.asarray(down_depth, dtype=np.float64)
    down = down / np.linalg.norm(down)
    reading = np.linalg.solve(np.asarray(axes, dtype=np.float64), -down) * magnitude_g * ACCEL_COUNTS_PER_G
    x, y, z = (int(v) for v in np.round(reading))
    return AccelSample(x=x, y=y, z=z, tilt_angle=tilt_angle, tilt_status=tilt_status)
