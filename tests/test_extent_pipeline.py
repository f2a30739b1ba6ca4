"""Support-extent ground truth (nyud.synth.extent) and its path into a dataset and `nyud score`.

Hand-computed cameras over hand-placed surfaces; open3d against an exact float64 ray-rectangle
test on hypothesis-generated scenes; properties on a real synth output; one end-to-end run
synth -> extract -> labelme import -> build --extents -> nyud score.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from nyud.camera import Intrinsics
from nyud.errors import InputFormatError
from nyud.synth import extent as E
from nyud.synth.geometry import Box, Cylinder, Quad, yaw_matrix

# -- hand-placed scenes -----------------------------------------------------------------------

#: a camera looking straight down: image x -> world +x, image y (down) -> world +z, optical axis -> -y
DOWN = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
#: a camera looking straight up (image y -> world -z)
UP = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
INTR = Intrinsics(fx=100.0, fy=100.0, cx=50.0, cy=50.0, width=100, height=100)


def _obj(oid, name, parts, sclass, supporter=None, stype=None):
    from nyud.synth.scene import _part_dict

    return {"object_id": oid, "name": name, "structure_class": sclass, "supporter": supporter,
            "support_type": stype, "parts": [_part_dict(p) for p in parts],
            "planes": [pl for p in parts for pl in p.planes()]}


def _floor(x0, z0, x1, z1, oid=1):
    return _obj(oid, "floor", [Quad(((x0, 0, z0), (x1, 0, z0), (x1, 0, z1), (x0, 0, z1)))], 1)


def _extent(objects, rotation, centre):
    surfaces = E.support_surfaces({"objects": objects})
    return E.support_extent(surfaces, rotation, np.asarray(centre, float), INTR)


def test_floor_seen_from_above_is_its_projection():
    # camera 2 m above the floor: pixel u sees x = 2 + 0.02 (u - 50), v sees z = 2 + 0.02 (v - 50);
    # x in [1.49, 2.49] -> u in [24.5, 74.5] -> columns 25..74; z in [1.49, 2.99] -> rows 25..99
    got = _extent([_floor(1.49, 1.49, 2.49, 2.99)], DOWN, (2, 2, 2))
    want = np.zeros((100, 100), bool)
    want[25:100, 25:75] = True
    assert np.array_equal(got, want)


def test_table_top_and_hidden_floor_union():
    # table top 1 m below the camera (0.01 m per pixel): x in [1.7975, 2.2025] -> columns 30..70,
    # z in [1.4975, 1.7025] -> rows 0..20; its sides are vertical and its underside faces down
    table = _obj(2, "table", [Box((2.0, 0.5, 1.6), (0.405, 1.0, 0.205))], 3, 1, 1)
    floor = _floor(1.49, 1.49, 2.49, 2.99)
    want_table = np.zeros((100, 100), bool)
    want_table[0:21, 30:71] = True
    assert np.array_equal(_extent([table], DOWN, (2, 2, 2)), want_table)
    want = want_table.copy()
    want[25:100, 25:75] = True
    assert np.array_equal(_extent([floor, table], DOWN, (2, 2, 2)), want)
    # a second table standing on the floor hides part of it: the extent does not change
    other = _obj(3, "table", [Box((2.0, 0.5, 2.5), (0.2, 1.0, 0.2))], 3, 1, 1)
    on_floor = _extent([floor, other], DOWN, (2, 2, 2))
    assert np.array_equal(on_floor | want_table, want)
    assert on_floor[50, 50] and on_floor[25:100, 25:75].all()


def test_only_upward_faces_below_the_camera():
    box = _obj(2, "table", [Box((2.0, 1.5, 2.0), (0.5, 1.0, 0.5))], 3, 1, 1)  # y 1.0 .. 2.0
    # from below, the underside faces down and the top is above the camera: nothing
    assert not _extent([box], UP, (2, 0.5, 2)).any()
    # a sheet floor above the camera is not met from above either
    assert not _extent([_floor(0, 0, 4, 4)], UP, (2, -1.0, 2)).any()
    # from above the same box top is there
    assert _extent([box], DOWN, (2, 3, 2))[50, 50]


def test_props_count_only_when_they_hold_something():
    cup = Cylinder((2.0, 0.05, 2.0), 0.1, 0.1)
    lone_cup = _obj(2, "cup", [cup], 4, 1, 1)
    assert not _extent([lone_cup], DOWN, (2, 2, 2)).any()
    book = _obj(2, "book", [Box((2.0, 0.02, 2.0), (0.4, 0.04, 0.4))], 4, 1, 1)
    cup_on_book = _obj(3, "cup", [Cylinder((2.0, 0.09, 2.0), 0.05, 0.1)], 4, 2, 1)
    got = _extent([book, cup_on_book], DOWN, (2, 2, 2))
    # book top 1.96 m below: x in [1.8, 2.2] -> u in 50 +- 10.2 -> 40..60
    want = np.zeros((100, 100), bool)
    want[40:61, 40:61] = True
    assert np.array_equal(got, want)
    assert E.supporting_objects({"objects": [book, cup_on_book]}) == {2}


def test_malformed_planes_name_the_object(tmp_path):
    bad = _floor(0, 0, 1, 1)
    bad["planes"][0]["polygon"] = [[0, 0, 0], [1, 0, 0]]
    with pytest.raises(InputFormatError, match="object 1") as info:
        E.support_surfaces({"objects": [bad]}, path=tmp_path / "scene.json")
    assert info.value.path.endswith("scene.json")
    with pytest.raises(ValueError, match="convex"):
        E.fan_triangles(np.array([[0, 0, 0], [2, 0, 0], [1, 0, 0.2], [1, 0, 2.0]]))
    bad["planes"][0]["polygon"] = [[0, 0, 0], [2, 0, 0], [1, 0, 0.2], [1, 0, 2.0]]
    with pytest.raises(InputFormatError, match="not convex"):
        E.support_surfaces({"objects": [bad]})
    with pytest.raises(InputFormatError, match="lack a field"):
        E.support_surfaces({"objects": [{"name": "floor"}]})


# -- open3d against an exact float64 reference on random scenes -------------------------------

SMALL = Intrinsics(fx=30.0, fy=30.0, cx=19.5, cy=14.5, width=40, height=30)


@settings(max_examples=40, deadline=None)
@given(cx=st.floats(-1, 1), cz=st.floats(0.5, 2.5), sx=st.floats(0.1, 1.5), sz=st.floats(0.1, 1.5),
       yaw=st.floats(-3.1, 3.1), top=st.floats(0.1, 1.1), height=st.floats(1.2, 1.6),
       cam_yaw=st.floats(-0.6, 0.6), pitch=st.floats(-1.2, -0.2))
def test_raycast_matches_exact_reference(cx, cz, sx, sz, yaw, top, height, cam_yaw, pitch):
    from nyud.synth.rig import look_rotation

    table = _obj(1, "table", [Box((cx, top / 2, cz), (sx, top, sz), yaw)], 3)
    rotation = look_rotation(cam_yaw, pitch, 0.0)
    centre = np.array([0.0, height, 0.0])
    got = E.support_extent(E.support_surfaces({"objects": [table]}), rotation, centre, SMALL)
    # reference: ray-plane intersection at y = top, then the point in the box's own frame
    v, u = np.mgrid[0:SMALL.height, 0:SMALL.width].astype(np.float64)
    d = np.stack([(u - SMALL.cx) / SMALL.fx, (v - SMALL.cy) / SMALL.fy, np.ones_like(u)], -1) @ rotation.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (top - height) / d[..., 1]
    p = centre + t[..., None] * d
    local = (p - [cx, top, cz]) @ yaw_matrix(yaw)  # R^T (p - c) as row vectors
    margin = np.minimum(sx / 2 - np.abs(local[..., 0]), sz / 2 - np.abs(local[..., 2]))
    want = (t > 0) & (margin >= 0)
    clear = ~((t > 0) & (np.abs(margin) < 1e-4 * np.maximum(t, 1)))  # float32 at the edges
    assert np.array_equal(got[clear], want[clear])


# -- a real synth output ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def synth_out(tmp_path_factory):
    from nyud.synth import SynthConfig, generate

    out = tmp_path_factory.mktemp("extent") / "synth"
    generate(out, SynthConfig(scenes=2, seed=3, duration=0.4, calibration_views=0,
                              labelled_per_scene=2), workers=1)
    return out


def _truth(out, frame_id):
    arrays = np.load(out / "truth" / f"{frame_id}.npz")
    meta = json.loads((out / "truth" / f"{frame_id}.json").read_text())
    return arrays, meta


def test_write_extents_properties(synth_out, tmp_path):
    n = E.write_extents(synth_out)
    frames = list(E.labelled_frames(synth_out))
    assert n == len(frames) >= 2
    camera = E.synth_camera(synth_out)
    rays = E.camera_rays(camera.rgb)
    hidden_total = with_floor = 0
    for scene_id, fid in frames:
        with np.load(synth_out / "extents" / f"{fid}.npz") as data:
            extent = data["extent"]
        assert extent.dtype == bool and extent.shape == (480, 640)
        arrays, meta = _truth(synth_out, fid)
        names = meta["class_names"]
        labels = arrays["labels"]
        floor = labels == names.index("floor") + 1
        assert extent[floor].all()  # the visible floor, pixel for pixel
        with_floor += bool(floor.any())  # (cluttered views near furniture may show no floor)
        # visible upward faces of support objects are in it
        support_ids = E.supporting_objects(json.loads((synth_out / "truth" / scene_id / "scene.json").read_text()))
        up = np.isin(arrays["object_ids"], list(support_ids)) & (arrays["normals"][..., 1] > 0.99)
        # the camera images come from the grid caster and the extent from open3d's rays over the
        # support polygons: the two may disagree on a face's edge pixels (at most 1e-4 of the
        # pixels, tests/test_synth_raster.py), never inside a face
        inside = ndimage.binary_erosion(up)
        assert extent[inside].all()
        assert (up & ~extent).sum() <= max(1, 1e-4 * up.sum())
        # above the horizon no ray meets a surface below the camera
        rotation = np.asarray(meta["rgb_pose"]["rotation"])
        above = (rays @ rotation.T)[..., 1] >= 0
        assert above.any() and not extent[above].any()
        # in these rectangular rooms nothing lies beyond a wall
        wall = labels == names.index("wall") + 1
        assert wall.any() and not extent[wall].any()
        # hidden parts: extent pixels showing something that is not a support face
        # (objects standing on the floor, the sides of furniture, props on tables)
        hidden = extent & ~up & ~floor
        hidden_total += int(hidden.sum())
        assert hidden.sum() > 100
        shown = {int(i) for i in np.unique(arrays["object_ids"][hidden])}
        assert shown - set(support_ids)  # some of them are props / non-support objects
    assert hidden_total > 0 and with_floor >= 1
    # reproducible bytes
    before = {p: p.read_bytes() for p in (synth_out / "extents").rglob("*.npz")}
    E.write_extents(synth_out)
    assert {p: p.read_bytes() for p in (synth_out / "extents").rglob("*.npz")} == before
    # per scene, from the truth folder alone (no scenes.json): the same files
    scenes = sorted({s for s, _ in frames})
    assert sum(E.write_scene_extents(synth_out, s, dest=tmp_path) for s in scenes) == n
    assert {p.relative_to(tmp_path): p.read_bytes() for p in tmp_path.rglob("*.npz")} == {
        p.relative_to(synth_out / "extents"): b for p, b in before.items()}


def test_real_frame_matches_obvious_polygon_test(synth_out):
    """open3d over triangles vs intersecting every ray with every support plane in float64 and
    testing the hit against the polygon (matplotlib's point-in-polygon)."""
    from matplotlib.path import Path as PolygonPath

    scene_id, fid = next(iter(E.labelled_frames(synth_out)))
    camera = E.synth_camera(synth_out)
    surfaces = E.scene_surfaces(synth_out, scene_id)
    rotation, centre = E.frame_pose(synth_out, fid)
    got = E.frame_extent(synth_out, fid)
    d = E.camera_rays(camera.rgb).astype(np.float64) @ rotation.T
    want = np.zeros(got.shape, bool)
    for surface in E.visible_from(surfaces, centre):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (surface.height - centre[1]) / d[..., 1]
        ahead = t > 0
        hit = centre + t[ahead][:, None] * d[ahead]
        want[ahead] |= PolygonPath(surface.polygon[:, [0, 2]]).contains_points(hit[:, [0, 2]])
    assert want.mean() > 0.2
    assert np.count_nonzero(got != want) <= 1e-4 * got.size  # measured: 0 px


def test_missing_synth_output_is_named(tmp_path):
    with pytest.raises(InputFormatError, match="scenes.json"):
        E.write_extents(tmp_path)


# -- end to end: synth -> extract -> import -> build --extents -> score ------------------------

def _nyud(*args, cwd=None):
    env = dict(os.environ, NYUD_HOME=str(cwd / "store"))
    done = subprocess.run([sys.executable, "-m", "nyud", "--quiet", *map(str, args)], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout


def _submission(folder: Path, masks: dict[str, np.ndarray], method: str, dataset: str) -> Path:
    import cv2

    for fid, mask in masks.items():
        (folder / fid).parent.mkdir(parents=True, exist_ok=True)
        assert cv2.imwrite(str(folder / f"{fid}.png"), mask.astype(np.uint16))
    (folder / "manifest.json").write_text(json.dumps(
        {"method": method, "task": "extent", "dataset": dataset, "split": "test"}))
    return folder


@pytest.mark.slow
def test_end_to_end_extent_scoring(synth_out, tmp_path):
    from scipy import ndimage

    from nyud.store import DatasetStore

    E.write_extents(synth_out)
    work = tmp_path
    _nyud("extract", synth_out / "scenes", "-o", work / "frames", "--select",
          f"labelled:{synth_out / 'labelme'}", "--workers", "1", cwd=work)
    _nyud("labelme", "import", synth_out / "labelme", "--support", synth_out / "support",
          "-o", work / "ann", cwd=work)
    _nyud("build", "--frames", work / "frames", "--annotations", work / "ann", "--name", "syn",
          "--version", "1.0.0", cwd=work)
    out = _nyud("build", "--frames", work / "frames", "--annotations", work / "ann", "--name", "syn",
                "--version", "1.1.0", "--parent", "1.0.0", "--extents", synth_out / "extents", cwd=work)
    assert "(minor, parent 1.0.0)" in out and "with extents" in out
    with DatasetStore(work / "store").open("syn", "1.1.0") as ds:
        test_ids = ds.splits["default"]["test"]
        truth = {fid: ds.read_extent(fid) for fid in test_ids}
    assert test_ids and all(m is not None for m in truth.values())
    for fid, mask in truth.items():
        with np.load(synth_out / "extents" / f"{fid}.npz") as data:
            assert np.array_equal(mask, data["extent"])

    def score(masks, method):
        sub = _submission(work / method, masks, method, "syn@1.1.0")
        _nyud("score", sub, "-o", work / f"{method}.json", cwd=work)
        result = json.loads((work / f"{method}.json").read_text())
        assert result["task"] == "extent" and result["frames_scored"] == len(masks)
        return {int(w): e for w, e in result["metrics"]["boundary_band_error"].items()}

    perfect = score(truth, "copy")
    assert all(e == 0.0 for e in perfect.values())
    # 4-connected erosion; the image border is not a boundary of the extent, so do not erode there
    def erode(k):
        return {f: ndimage.binary_erosion(m, iterations=k, border_value=1) for f, m in truth.items()}

    eroded1, eroded3 = score(erode(1), "erode1"), score(erode(3), "erode3")
    widths = sorted(eroded1)
    assert widths[0] == 1 and 0 < eroded1[1] == eroded3[1]  # both miss all inner boundary pixels
    for w in widths[1:]:
        assert 0 < eroded1[w] < eroded3[w]  # a larger perturbation, a larger error
    # errors lie within 1 (3) pixels of the boundary: beyond that the band only adds correct pixels
    assert all(eroded1[a] > eroded1[b] for a, b in zip(widths[1:], widths[2:]))
    assert all(eroded3[a] > eroded3[b] for a, b in zip(widths[3:], widths[4:]))
    # the 4-connected erosion by one step misses exactly the inner boundary pixels: at w = 1
    # (the boundary pixels of both sides) that is about half of the band
    assert 0.3 < eroded1[1] < 0.7


# -- whole-scene fusion and augmentation (`nyud fuse`, sections 8.1, 8.3.6-8.4) ---------------

def test_fuse_a_scene_with_true_and_tracked_poses_and_augment_it(synth_out, tmp_path, capsys):
    from nyud.cli import main

    scene = json.loads((synth_out / "scenes.json").read_text())["scenes"][0]["id"]
    out = tmp_path / "fused"
    assert main(["fuse", str(synth_out), scene, "-o", str(out), "--voxel", "0.08", "--augment"]) == 0
    report = json.loads((out / "report.json").read_text())
    fused, augmented = report["fused"], report["augmented"]
    # the fused surface lies on the true surfaces (within a fraction of a voxel), and the
    # completed boundary and planes reach more of the true floor, walls and ceiling
    assert fused["accuracy_median"] < 0.02
    assert augmented["structure_coverage"] > 1.3 * fused["structure_coverage"] > 0
    assert augmented["floor_plan_iou"] > 0.5 and augmented["boundary_voxels"] > 0
    with np.load(out / "volume.npz", allow_pickle=False) as v:
        assert set(np.unique(v["states"])) <= {-1, 0, 1} and (v["states"] == 1).any()
    for name in ("mesh.ply", "augmented.ply"):
        assert (out / name).stat().st_size > 1000
    # ICP tracking from the first true pose drifts, but little over a short sweep
    icp = tmp_path / "icp"
    assert main(["fuse", str(synth_out), scene, "-o", str(icp), "--voxel", "0.08", "--poses", "icp"]) == 0
    drift = json.loads((icp / "report.json").read_text())["pose_error"]
    assert 0 < drift["max_position_m"] < 0.05 and drift["max_rotation_deg"] < 2.0
    # a scene that is not there: one message, exit 2, nothing written
    capsys.readouterr()
    assert main(["fuse", str(synth_out), "no_such_scene", "-o", str(tmp_path / "x")]) == 2
    assert "no_such_scene" in capsys.readouterr().err and not (tmp_path / "x").exists()
