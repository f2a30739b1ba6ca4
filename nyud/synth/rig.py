"""The Kinect rig: camera placement from the NYU extrinsics, pixel rays, the hand-held path, timing.

Camera frames are OpenCV's (x right, y down, z forward); the world is y-up (see
:mod:`nyud.synth.geometry`). The rig is carried by its depth (IR) camera pose ``(R_wd, C_d)``
(``P_world = R_wd @ P_depth + C_d``).

Placement of the RGB camera (nyu-formats.md section 2). The toolbox maps depth-camera points
with ``P' = R P + T`` where the literal ``R`` (``CameraParams.rotation``) has det -1 and is close
to ``-I``, and ``T = [t_x, t_z, t_y]`` (``CameraParams.translation``), then divides by ``P'_z``.
Since the division cancels an overall sign, this projects exactly like the proper rigid motion
``P_rgb = Q P - T`` with ``Q = -R`` (det +1, close to I). We therefore place the RGB camera with
rotation ``Q`` at ``C_rgb = Q^T T`` in the depth frame (about 2.5 cm to the right of the IR
camera, as on the real Kinect), so the toolbox registration maps our depth onto our RGB image.
The projector sits 7.5 cm to the right of the IR camera, so shadows fall on the left edges of
objects (thesis section 3.2.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.camera import CameraParams, Intrinsics

#: IR projector offset from the IR camera along the camera's +x axis (m)
PROJECTOR_BASELINE = 0.075
#: camera pitch of a hand-held view: mean and spread (rad, negative = down), see HandheldPath.random
PITCH = (-0.145, 0.1)
#: half the vertical field of view of the Kinect RGB camera (rad; fy = 519 px, 480 rows)
HALF_VFOV = float(np.arctan2(240.0, 519.0))
#: how far inside the bottom edge (rad) the operator keeps the foot of what the view is aimed at
FRAME_MARGIN = 0.12
#: pan rate of the hand-held sweep (rad/s)
PAN_RATE = (0.6, 1.1)
#: Kinect device clock (ticks per second) of the frame timestamps
DEVICE_CLOCK_HZ = 60_000_000
#: nominal frame period of both cameras (s)
FRAME_PERIOD = 1.0 / 30.0


def rgb_extrinsics(camera: CameraParams) -> tuple[np.ndarray, np.ndarray]:
    """Proper rotation ``Q`` and RGB centre ``C`` (in the depth frame) equivalent to the toolbox's map.

    ``P_rgb = Q @ (P_depth - C)`` projects exactly like ``R @ P_depth + T`` (see module docstring).
    """
    rot = np.asarray(camera.rotation, dtype=np.float64)
    q = -rot if np.linalg.det(rot) < 0 else rot
    t = np.asarray(camera.translation, dtype=np.float64)
    if np.linalg.det(rot) < 0:
        return q, q.T @ t
    return q, -q.T @ t


def pixel_rays(intr: Intrinsics, distorted: bool, supersample: int = 1) -> np.ndarray:
    """Camera-frame ray directions ``(H*s, W*s, 3)`` with z = 1 for every pixel centre.

    ``distorted=True`` gives the rays of the raw (distorted) image: each pixel's normalised
    coordinate is undistorted with OpenCV's iterative inverse of the ``(k1, k2, p1, p2, k3)``
    model, the same model the toolbox's Bouguet ``rect`` applies when undistorting (section 4).
    ``distorted=False`` gives an ideal pinhole camera with the same ``K`` (the undistorted image).
    Pixel centres are at integer 0-based coordinates (OpenCV and ``rect`` convention).
    """
    import cv2

    s = supersample
    u = (np.arange(intr.width * s) + 0.5) / s - 0.5
    v = (np.arange(intr.height * s) + 0.5) / s - 0.5
    uu, vv = np.meshgrid(u, v)
    if distorted:
        pts = np.stack([uu.ravel(), vv.ravel()], 1).astype(np.float64)[:, None, :]
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
        und = cv2.undistortPoints(pts, intr.matrix, intr.distortion, None, None, criteria=crit)[:, 0, :]
        x, y = und[:, 0].reshape(uu.shape), und[:, 1].reshape(uu.shape)
    else:
        x, y = (uu - intr.cx) / intr.fx, (vv - intr.cy) / intr.fy
    return np.stack([x, y, np.ones_like(x)], -1)


def look_rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """World-from-camera rotation for a camera looking along ``(sin yaw cos p, sin p, cos yaw cos p)``."""
    f = np.array([np.sin(yaw) * np.cos(pitch), np.sin(pitch), np.cos(yaw) * np.cos(pitch)])
    right = np.cross(f, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(f, right)
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * right + s * down, -s * right + c * down
    return np.stack([x, y, f], 1)


@dataclass(frozen=True)
class HandheldPath:
    """A steady hand-carried pan: position drift, yaw sweep, small pitch/roll wobble (hand shake).

    ``pose(t)`` returns the depth camera's ``(R_wd, C_d)`` at time ``t`` seconds after the start.
    """

    start: tuple[float, float, float]
    drift: tuple[float, float, float]
    yaw0: float
    yaw_sweep: float
    pitch0: float
    duration: float
    wobble: tuple[float, ...]  # amplitudes/frequencies/phases of hand shake
    roll0: float = 0.0

    @classmethod
    def random(cls, rng: np.random.Generator, stand: tuple[float, float], view_yaw: float,
               duration: float, subject_distance: float | None = None) -> HandheldPath:
        """A random hand-held pan around ``view_yaw`` from ``stand``.

        ``subject_distance`` (m, floor distance to the near edge of the piece the view is aimed
        at): the operator tilts the rig down at least until the piece's foot is
        ``FRAME_MARGIN`` inside the bottom of the image, ``atan(height / distance) - (half
        vertical field of view - margin)``, as one frames what one photographs.
        """
        # a person holding the rig: NYU V2's gravity-aligning rotations (Gupta et al., 1,449
        # frames, camera_rotations_NYU.txt) put the camera pitch at 8 deg down (median; 5-95 %:
        # 1 deg up .. 19 deg down) with under 1 deg of roll
        height = float(np.clip(rng.normal(1.38, 0.12), 1.1, 1.7))
        # a damped rig: pans of 0.6-1.1 rad/s, drifts below 0.25 m/s, millimetre hand shake at 0.5-1.5 Hz
        sweep = rng.uniform(*PAN_RATE) * duration * (1 if rng.random() < 0.5 else -1)
        side = np.array([np.cos(view_yaw), 0.0, -np.sin(view_yaw)])
        drift = side * rng.uniform(-0.25, 0.25) * duration + np.array([0, rng.uniform(-0.03, 0.03) * duration, 0])
        wobble = tuple(float(v) for v in np.concatenate([rng.uniform(0.001, 0.003, 3), rng.uniform(0.5, 1.5, 3),
                                                         rng.uniform(0, 2 * np.pi, 3)]))
        pitch = float(np.clip(rng.normal(*PITCH), -0.42, 0.1))
        if subject_distance is not None:
            pitch = min(pitch, -(float(np.arctan2(height, subject_distance)) - HALF_VFOV + FRAME_MARGIN))
            pitch = max(pitch, -0.7)
        return cls(start=(stand[0], height, stand[1]), drift=tuple(float(v) for v in drift), yaw0=view_yaw - sweep / 2,
                   yaw_sweep=float(sweep), pitch0=pitch,
                   duration=duration, wobble=wobble, roll0=float(np.clip(rng.normal(0.0, 0.012), -0.04, 0.04)))

    def _state(self, t: float) -> tuple[np.ndarray, float, float, float]:
        u = t / self.duration  # no clipping: accelerometer samples run a little past the last frame
        ease = u  # a steady pan already under way when the clip starts (operators keep moving)
        amp, freq, phase = self.wobble[0:3], self.wobble[3:6], self.wobble[6:9]
        shake = [a * np.sin(2 * np.pi * f * t + p) for a, f, p in zip(amp, freq, phase)]
        pos = np.asarray(self.start) + ease * np.asarray(self.drift) + np.array([shake[0], shake[1], shake[2]])
        yaw = self.yaw0 + self.yaw_sweep * ease + 5 * shake[2]
        pitch = self.pitch0 + 4 * shake[0]
        roll = self.roll0 + 3 * shake[1]
        return pos, yaw, pitch, roll

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        pos, yaw, pitch, roll = self._state(t)
        return look_rotation(yaw, pitch, roll), pos

    def acceleration(self, t: float, h: float = 1e-3) -> np.ndarray:
        """Linear acceleration of the IR camera centre (world, m/s^2), by central differences."""
        return (self._state(t + h)[0] - 2 * self._state(t)[0] + self._state(t - h)[0]) / (h * h)


@dataclass(frozen=True)
class StreamEvent:
    """One file of the dump: kind 'd'/'r'/'a', capture time (s from start), host time, device timestamp."""

    kind: str
    capture_time: float
    host_time: float
    device_timestamp: int


def stream_schedule(rng: np.random.Generator, duration: float, epoch: float,
                    drop_rate: float = 0.02) -> list[StreamEvent]:
    """Independent depth, RGB and accelerometer streams as ``fakenect record`` would dump them.

    Depth and RGB run at ~30 Hz with their own phase, delivery latency and jitter, and drop
    frames at ``drop_rate``; accelerometer dumps follow every event-loop iteration (~every 8 ms)
    once a frame has arrived and carry the last frame's device timestamp (nyu-formats.md section
    1). Host times (write order) are strictly increasing at microsecond resolution.
    """
    dev0 = int(rng.integers(0, 2**32))
    period = FRAME_PERIOD * (1 + rng.normal(0, 2e-5))
    events = []
    for kind, latency in (("d", rng.uniform(0.006, 0.012)), ("r", rng.uniform(0.015, 0.03))):
        phase = rng.uniform(0, period)
        k = 0
        while phase + k * period < duration:
            t = phase + k * period
            k += 1
            if rng.random() < drop_rate:
                continue
            host = t + latency + abs(rng.normal(0, 0.0015))
            events.append(StreamEvent(kind, t, host, (dev0 + int(round(t * DEVICE_CLOCK_HZ))) % 2**32))
    events.sort(key=lambda e: e.host_time)
    first = events[0].host_time
    out, last_ts, t = [], None, first
    frames = iter(events)
    pending = next(frames, None)
    while t < duration + 0.04:
        while pending is not None and pending.host_time <= t:
            out.append(pending)
            last_ts = pending.device_timestamp
            pending = next(frames, None)
        if last_ts is not None:
            out.append(StreamEvent("a", t, t, last_ts))
        t += rng.exponential(0.008) + 0.001
    while pending is not None:
        out.append(pending)
        pending = next(frames, None)
    out.sort(key=lambda e: e.host_time)
    # unique, strictly increasing microsecond host times (the file names are keys)
    result, prev = [], -1
    for e in out:
        micros = max(int(round((epoch + e.host_time) * 1e6)), prev + 1)
        prev = micros
        result.append(StreamEvent(e.kind, e.capture_time, micros / 1e6, e.device_timestamp))
    return result


def accel_counts(r_wd: np.ndarray, linear_acc: np.ndarray, counts_per_g: float = 819.0,
                 g: float = 9.80665) -> np.ndarray:
    """Raw accelerometer counts of the specific force, in the sensor axes (x right, y up, z back).

    The specific force is ``a - g_vec`` (at rest: 1 g upwards); it is expressed in the depth camera
    frame and flipped to the accelerometer's axes ``(x, -y, -z)``, so a level rig at rest reads
    ``(0, +819, 0)`` (``FREENECT_COUNTS_PER_G = 819``).
    """
    force_world = linear_acc + np.array([0.0, g, 0.0])
    force_cam = r_wd.T @ force_world
    return np.round(force_cam * np.array([1.0, -1.0, -1.0]) / g * counts_per_g).astype(int)
