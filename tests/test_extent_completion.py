"""Single-frame completion pieces (thesis sections 8.2-8.4), the completion truth, a real frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nyud.baselines.extent.completion import (
    PLANE_CLASSES,
    CompletionConfig,
    TopDown,
    augment_volume,
    complete_frame,
    complete_ternary,
    extrusion_scores,
    floor_plan_image,
    rule_classes,
)
from nyud.baselines.geometry.tsdf import FREE, UNKNOWN
from nyud.metrics.completion import GRID_SHAPE
from nyud.synth.completion import frustum_mask, room_interior, solid_occupancy_camera

FRAME = Path(__file__).resolve().parents[2] / "shared" / "anchors" / "nyu" / "rcnn-depth-demo-data"
if not FRAME.exists():
    FRAME = Path("/work/shared/anchors/nyu/rcnn-depth-demo-data")


# ------------------------------------------------------------------ the score map of Table 8.1
def test_extrusion_scores_match_a_hand_computation():
    # a one-row strip of 4 floor cells (5 cm) x 3 heights (0, .1, .2 m)
    z, x = np.meshgrid([0.0, 0.1, 0.2], [0.025, 0.075, 0.125, 0.175], indexing="ij")
    room = np.stack([x, np.full_like(x, 0.025), z], axis=-1)           # (3, 4, 3)
    top = TopDown(0.0, 0.0, 0.05, (1, 4))
    visible = np.zeros((3, 4), bool)
    visible[2, 3] = True
    low = np.array([[True, False, False, False]])                      # a surface at 0.1 m over cell 0
    high = np.array([[False, False, True, False]])                     # one at 0.2 m over cell 2
    got = extrusion_scores(visible, room, top, [(0.1, low, 0.8), (0.2, high, 0.3)], sigma=0.1)
    e = np.exp
    d_low = np.array([0, 1, 2, 3]) * 0.05                              # distance to cell 0
    d_high = np.abs(np.array([0, 1, 2, 3]) - 2) * 0.05
    want = np.zeros((3, 4))
    for k, height in enumerate((0.0, 0.1, 0.2)):
        a = 0.8 * e(-d_low / 0.1) if height <= 0.1 else np.zeros(4)
        b = 0.3 * e(-d_high / 0.1)
        want[k] = np.maximum(a, b)
    want[2, 3] = 1.0                                                   # observed: 1
    np.testing.assert_allclose(got, want, rtol=1e-6)
    assert got.dtype == np.float32
    # no surfaces: the observed cells only; a surface with p = 0 adds nothing
    np.testing.assert_array_equal(extrusion_scores(visible, room, top, [(0.1, low, 0.0)], sigma=0.1),
                                  visible.astype(np.float32))


def test_score_map_method_is_scored_at_its_reference_fpr(tmp_path):
    import json

    from nyud.reproduce import Job, matched_fpr_args

    (tmp_path / "results").mkdir()
    job = Job("completion-support-scores", "completion", "default", "default")
    assert matched_fpr_args(job, tmp_path) == []                       # no reference result yet
    (tmp_path / "results" / "completion-ccrf.json").write_text(
        json.dumps({"metrics": {"completion_fpr": 0.0625}}))
    assert matched_fpr_args(job, tmp_path) == ["--completion-fpr", "0.0625"]
    assert matched_fpr_args(Job("completion-ccrf", "completion", "default", "default"), tmp_path) == []


# ------------------------------------------------------------------ augmentation (section 8.4)
def test_augmentation_writes_every_voxel_met_or_only_unknown_ones():
    tsdf = np.ones((9, 9, 9))
    weight = np.zeros((9, 9, 9))
    weight[4, 4, 5] = 3.0   # an observed voxel just above the completed surface
    tsdf[4, 4, 5] = 0.9
    surface, normal = np.array([[4.0, 4.0, 4.0]]), np.array([[0.0, 0.0, 1.0]])
    t_all, w_all = augment_volume(tsdf, weight, surface, normal, trunc_voxels=3)
    t_unk, w_unk = augment_volume(tsdf, weight, surface, normal, trunc_voxels=3, unknown_only=True)
    column_all = t_all[4, 4, 1:8]
    # signed distance along the normal in units of the truncation, every voxel on the line
    np.testing.assert_allclose(column_all, [-1, -2 / 3, -1 / 3, 0, 1 / 3, 2 / 3, 1])
    assert w_all[4, 4, 1:8].tolist() == [1.0] * 7
    # the thesis's rule overwrites the measurement; ours keeps it and fills the rest
    assert t_all[4, 4, 5] == pytest.approx(1 / 3) and w_all[4, 4, 5] == 1.0
    assert t_unk[4, 4, 5] == 0.9 and w_unk[4, 4, 5] == 3.0
    assert t_unk[4, 4, 4] == 0.0 and w_unk[4, 4, 6] == 1.0
    assert weight[4, 4, 5] == 3.0 and tsdf[4, 4, 4] == 1.0  # inputs untouched


def _augment_one_line_at_a_time(tsdf, weight, surface, normals, trunc_voxels, unknown_only):
    """The obvious loop: one skimage ``line_nd`` per surface voxel and side, later writes win."""
    from skimage.draw import line_nd

    out_t, out_w = tsdf.astype(float).copy(), weight.astype(float).copy()
    for s, n in zip(surface, normals):
        for sign in (1.0, -1.0):
            coords = np.stack(line_nd(s, s + sign * trunc_voxels * n, endpoint=True), axis=1)
            coords = coords[np.all((coords >= 0) & (coords < tsdf.shape), axis=1)]
            for c in coords:
                c = tuple(c)
                if unknown_only and weight[c] != 0:
                    continue
                out_t[c] = np.clip(np.dot(np.array(c) - s, n) / trunc_voxels, -1, 1)
                out_w[c] = 1.0
    return out_t, out_w


@pytest.mark.parametrize("unknown_only", [False, True])
def test_vectorised_augmentation_equals_one_bresenham_line_at_a_time(unknown_only):
    rng = np.random.default_rng(7)
    tsdf = rng.uniform(-1, 1, (12, 12, 12))
    weight = (rng.random((12, 12, 12)) < 0.3) * 2.0
    # crowded surfaces (lines overlap and leave the volume), axis-aligned and oblique normals,
    # and voxel coordinates on .5 (skimage's round-half special case)
    surface = np.concatenate([rng.uniform(0, 11, (40, 3)), np.array([[2.5, 3.0, 4.5], [0.0, 0.0, 0.0]])])
    normals = rng.normal(size=(42, 3))
    normals[:5] = [[0, 0, 1], [1, 0, 0], [0, -1, 0], [0.6, 0.8, 0], [0, 0, -1]]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    for trunc in (1, 3):
        want = _augment_one_line_at_a_time(tsdf, weight, surface, normals, trunc, unknown_only)
        got = augment_volume(tsdf, weight, surface, normals, trunc_voxels=trunc, unknown_only=unknown_only)
        np.testing.assert_array_equal(got[1], want[1])
        np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12)


# ------------------------------------------------------------------ scene boundary (section 8.3.6)
def test_floor_plan_projection_and_completion_of_a_hidden_room_corner():
    """A 3 x 3 m room seen with one corner unknown: the CCRF closes the walls."""
    step = 0.1
    n = 40
    xs = (np.arange(n) + 0.5) * step - 0.5   # room x and y from -0.5 to 3.5
    xx, yy = np.meshgrid(xs, xs, indexing="xy")
    inside = (xx > 0) & (xx < 3) & (yy > 0) & (yy < 3)
    hidden = (xx > 2.0) & (yy > 2.0)
    room = np.stack([xx, yy, np.full_like(xx, 1.0)], axis=-1)[None]       # one layer at 1 m
    states = np.where(inside & ~hidden, FREE, UNKNOWN)[None].astype(np.int8)
    wall_x = np.concatenate([np.full(30, 3.05), np.linspace(0, 2.0, 30)])
    wall_y = np.concatenate([np.linspace(0, 2.0, 30), np.full(30, 3.05)])
    walls = np.stack([np.r_[wall_x, np.full(30, -0.05), np.linspace(0, 3, 30)],
                      np.r_[wall_y, np.linspace(0, 3, 30), np.full(30, -0.05)],
                      np.ones(120)], axis=1)
    image, grid = floor_plan_image(states, room, walls, step=step)
    assert set(np.unique(image)) == {-1, 0, 1}
    plan = complete_ternary(image, CompletionConfig())
    from nyud.baselines.inference.ccrf import solve_ising

    ising = solve_ising(image, connectivity=8)
    rc, ok = grid.cells(np.stack([xx[inside & hidden], yy[inside & hidden]], axis=1))
    ccrf_filled = plan[rc[ok, 0], rc[ok, 1]].mean()
    ising_filled = ising[rc[ok, 0], rc[ok, 1]].mean()
    # most of the hidden corner of the room is completed as interior, more than an Ising MRF does
    assert ccrf_filled > 0.8 and ccrf_filled > ising_filled


# ------------------------------------------------------------------ completion truth
def test_completion_truth_geometry():
    import open3d as o3d

    # a 1 m cube 2 m in front of the camera, in camera coordinates
    box = o3d.geometry.TriangleMesh.create_box(1.0, 1.0, 1.0)
    box.translate((-0.5, -0.5, 1.5))
    occ = solid_occupancy_camera([(np.asarray(box.vertices, np.float32), np.asarray(box.triangles, np.uint32))])
    assert occ.shape == GRID_SHAPE
    # cells: 0.05 m, z from 0.3; the cube covers z in [1.5, 2.5] -> k in [24, 44)
    assert occ[30, 48, 64] and not occ[10, 48, 64] and not occ[50, 48, 64]
    assert occ.sum() == pytest.approx(20 ** 3, rel=0.02)
    from nyud.camera import CameraParams

    intr = CameraParams.nyu_v2().rgb
    from nyud.synth.completion import camera_grid_points

    pts = camera_grid_points()
    fr = frustum_mask(pts, intr, intr.width, intr.height)
    assert fr[:, 48, 64].all()                     # the optical axis
    assert not fr[0, 0, 0]                         # a near corner is outside the image
    world = pts + np.array([2.0, 1.0, 0.0])
    interior = room_interior(world, {"rects": [[0, 0, 4, 4]], "height": 2.5})
    assert interior[40, 48, 64] and not interior[127, 48, 64]


def test_closed_part_meshes_takes_curved_mesh_parts_and_boxes():
    """Curved parts are Mesh records (arrays), boxes build theirs: both are closed solids."""
    from types import SimpleNamespace

    from nyud.synth.completion import closed_part_meshes
    from nyud.synth.geometry import Box
    from nyud.synth.meshes import sphere

    ball, box = sphere((0.0, 1.0, 0.0), 0.2), Box((1.0, 0.5, 0.0), (0.4, 0.4, 0.4))
    scene = SimpleNamespace(objects=[SimpleNamespace(name="lamp", parts=[ball, box]),
                                     SimpleNamespace(name="floor", parts=[box])])
    meshes = closed_part_meshes(scene)
    assert len(meshes) == 2                        # the floor (structure) is left out
    np.testing.assert_allclose(meshes[0][0], ball.vertices, atol=1e-6)
    assert len(meshes[1][1]) == 12                 # a box: 6 faces x 2 triangles


def test_completion_truth_reads_the_captures_own_parts_not_a_regenerated_scene():
    """write_scene_completion's geometry comes from scene.json's part records: for a scene of
    today's generator they give the same closed meshes as the scene itself (to the records'
    5-decimal rounding); a malformed record is one InputFormatError naming the field."""
    from nyud.errors import InputFormatError
    from nyud.synth.completion import closed_part_meshes, truth_objects
    from nyud.synth.scene import build_scene

    scene = build_scene("kitchen_0001", "kitchen", 7)
    records = {"objects": [obj.to_dict() for obj in scene.objects]}
    from_records = closed_part_meshes(truth_objects(records))
    from_scene = closed_part_meshes(scene)
    assert len(from_records) == len(from_scene) > 5
    for (v1, t1), (v2, t2) in zip(from_records, from_scene):
        np.testing.assert_allclose(v1, v2, atol=1e-5)
        np.testing.assert_array_equal(t1, t2)
    records["objects"][0]["parts"][0].pop("type")
    with pytest.raises(InputFormatError) as err:
        truth_objects(records, "truth/kitchen_0001/scene.json")
    assert err.value.field == "objects" and "scene.json" in str(err.value.path)


# ------------------------------------------------------------------ a real NYU frame
@pytest.mark.slow
def test_real_frame_runs_planes_classes_and_completion():
    cv2 = pytest.importorskip("cv2")
    depth = cv2.imread(str(FRAME / "depth.png"), cv2.IMREAD_UNCHANGED)
    if depth is None:
        pytest.skip(f"real frame not found under {FRAME}")
    from nyud.baselines.geometry.scene import analyse_scene
    from nyud.camera import CameraParams, Intrinsics

    rgb = CameraParams.nyu_v2().rgb
    intr = Intrinsics(fx=rgb.fx, fy=rgb.fy, cx=rgb.cx - 40, cy=rgb.cy - 45, width=depth.shape[1],
                      height=depth.shape[0])
    metres = depth.astype(np.float32) / 1000.0
    geometry = analyse_scene(metres, intr)
    result = complete_frame(metres, intr, geometry, rule_classes, CompletionConfig())
    classes = [PLANE_CLASSES[k] for k in result.plane_classes]
    assert "floor" in classes and "internal" in classes   # floor and the dining table's top
    assert result.visible.any()
    assert result.completed.sum() >= result.visible.sum()
    assert any(e.extent.sum() >= (e.observed == 1).sum() for e in result.plane_extents)


def test_store_knows_the_completion_grid_shape():
    from nyud.store.writer import GRID_EXTRAS

    assert set(GRID_EXTRAS.values()) == {GRID_SHAPE}


def test_chapter8_baseline_state_round_trips_without_pickle(tmp_path):
    from sklearn.ensemble import RandomForestClassifier

    from nyud.baselines import artifacts
    from nyud.baselines.extent.methods import CompletionCCRF
    from nyud.baselines.interface import DatasetInfo

    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(40, 10)), rng.integers(0, 4, 40)
    model = CompletionCCRF()
    model.forest_ = RandomForestClassifier(n_estimators=5, random_state=0).fit(x, y)
    model.training_planes_ = {name: int((y == k).sum()) for k, name in enumerate(PLANE_CLASSES)}
    model.trained_on = DatasetInfo("toy", "1.0.0")
    artifacts.save(model, tmp_path / "m.zip")
    back = artifacts.load(tmp_path / "m.zip")
    assert np.array_equal(back._classify(x), model._classify(x))
    assert back.training_planes_ == model.training_planes_
