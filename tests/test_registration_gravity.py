"""Gravity from accelerometer samples (nyud.capture.gravity) on hand-made samples."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nyud.camera import CameraParams
from nyud.capture import gravity as grav
from nyud.errors import ValidationError
from nyud.records import AccelSample

ONE_COUNT = 1.0 / 819.0  # radians of angle one count can move, near level


def test_level_kinect_reads_plus_y_and_has_zero_pitch_and_roll():
    g = grav.estimate_gravity(AccelSample(0, 819, 0))
    np.testing.assert_allclose(g.down_depth, [0, 1, 0], atol=1e-12)
    assert g.pitch == pytest.approx(0) and g.roll == pytest.approx(0)
    np.testing.assert_allclose(g.alignment_depth, np.eye(3), atol=1e-12)
    assert g.magnitude_g == pytest.approx(1.0)


def test_nose_up_30_degrees():
    # looking up by 30 deg: the reaction to gravity (up) has a +forward part, read on -z
    s = AccelSample(0, round(819 * math.cos(math.radians(30))), -round(819 * math.sin(math.radians(30))))
    g = grav.estimate_gravity(s)
    assert math.degrees(g.pitch) == pytest.approx(30, abs=0.1)
    assert g.roll == pytest.approx(0, abs=1e-12)
    # gravity points down and backwards in the camera frame (y down, z forward)
    assert g.down_depth[1] > 0.85 and g.down_depth[2] < -0.49


def test_clockwise_roll_10_degrees():
    # the right side dips: "up" leans towards the camera's left, read on -x
    s = AccelSample(-round(819 * math.sin(math.radians(10))), round(819 * math.cos(math.radians(10))), 0)
    g = grav.estimate_gravity(s)
    assert math.degrees(g.roll) == pytest.approx(10, abs=0.1)
    assert g.pitch == pytest.approx(0, abs=1e-12)


def test_upside_down_and_magnitude():
    g = grav.estimate_gravity(AccelSample(0, -1638, 0))
    np.testing.assert_allclose(g.down_depth, [0, -1, 0], atol=1e-12)
    assert abs(g.roll) == pytest.approx(math.pi) and g.magnitude_g == pytest.approx(2.0)


def test_alignment_levels_a_floor_seen_by_a_tilted_camera():
    pitch, roll = math.radians(-20), math.radians(7)  # looking down at the floor, slightly rolled
    A_true = grav.rotation_x(pitch) @ grav.rotation_z(roll)
    rng = np.random.default_rng(0)
    floor_level = np.stack([rng.uniform(-2, 2, 50), np.full(50, 1.3), rng.uniform(1, 5, 50)])  # y = 1.3 m below
    points_cam = A_true.T @ floor_level
    sample = grav.accel_sample_for(grav.down_from_pitch_roll(pitch, roll))
    A = grav.estimate_gravity(sample).alignment_depth
    levelled = A @ points_cam
    assert np.ptp(points_cam[1]) > 0.5  # tilted: the floor is not at one camera height
    assert np.ptp(levelled[1]) < 0.01  # level to within the count quantisation (~1e-3 rad over 5 m)
    assert np.median(levelled[1]) == pytest.approx(1.3, abs=0.01)
    np.testing.assert_allclose(A @ A.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(A) == pytest.approx(1.0)


def test_rgb_gravity_uses_the_proper_part_of_the_nyu_rotation():
    cam = CameraParams.nyu_v2()
    assert np.linalg.det(cam.rotation) < 0  # the toolbox's R = inv(-M'), det -1
    g = grav.estimate_gravity(AccelSample(100, 800, -150), cam)
    # the two cameras are nearly parallel: angle between the two gravity vectors < 0.5 deg
    angle = math.degrees(math.acos(float(np.clip(g.down_rgb @ g.down_depth, -1, 1))))
    assert 0 < angle < 0.5
    np.testing.assert_allclose(g.down_rgb, -cam.rotation @ g.down_depth, atol=1e-12)
    np.testing.assert_allclose(g.alignment_rgb @ g.down_rgb, [0, 1, 0], atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(-1.4, 1.4), st.floats(-3.0, 3.0), st.floats(0.8, 1.2))
def test_pitch_roll_round_trip(pitch, roll, magnitude):
    down = grav.down_from_pitch_roll(pitch, roll)
    assert grav.pitch_roll(down) == pytest.approx((pitch, roll), abs=1e-9)
    A = grav.gravity_alignment(down)
    np.testing.assert_allclose(A @ down, [0, 1, 0], atol=1e-9)
    sample = grav.accel_sample_for(down, magnitude_g=magnitude)
    est = grav.estimate_gravity(sample)
    # count rounding moves the direction by at most ~ sqrt(3)/2 counts over ~819*magnitude
    assert math.acos(min(1.0, float(est.down_depth @ down))) < 1.5 * ONE_COUNT / 0.8


def test_custom_axes_mounting():
    axes = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # rotated mounting
    s = grav.accel_sample_for([0.0, 1.0, 0.0], axes=axes)
    assert grav.estimate_gravity(s, axes=axes).down_depth == pytest.approx([0, 1, 0], abs=1e-12)
    assert (s.x, s.y, s.z) == (819, 0, 0)


def test_zero_reading_is_an_error():
    with pytest.raises(ValidationError, match="zero"):
        grav.estimate_gravity(AccelSample(0, 0, 0))
