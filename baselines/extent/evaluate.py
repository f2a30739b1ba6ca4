"""Scene-boundary IoU and plane-classification accuracy on synthetic frames (issue 20's reports).

``python -m nyud.baselines.extent.evaluate SYNTH_OUT FRAMES [--frames N]`` runs the single-frame
pipeline (:func:`nyud.baselines.extent.completion.complete_frame`, planes classified by the
hand-written :func:`~nyud.baselines.extent.completion.rule_classes`, or by a trained
``completion-*`` model with ``--model``) on the extracted frames of a ``nyud synth`` output and
prints, per frame and pooled:

- **floor-plan IoU** (section 8.3.6): the CCRF-completed room interior against the true floor
  plan (``truth/<scene>/floorplan.npz``), over the cells of our top-down image; our room frame is
  mapped to the synthetic world with the frame's true RGB pose;
- **plane classification accuracy** (section 8.2.2): each detected plane's predicted class
  against the class of the true object most of its pixels show (floor / wall / ceiling / else
  internal, from ``truth/<scene>/<stem>.npz``'s ``object_ids``) — for the hand-written rules and
  for the random forest trained on the planes of the first ``--train-scenes`` scenes and tested
  on the others;
- **plane detection precision and recall** (section 8.2) against the synthetic planes' truth
  (:func:`true_plane_labels`, :func:`match_planes`): a true plane is one planar face of one
  object (the ``planes`` of ``truth/<scene>/scene.json``) as seen in the frame, one connected
  image component at the detector's pixel stride with more than the detector's ``min_points``
  points; a detection and a true plane match when the IoU of their pixel sets is at least 0.5
  (one-to-one, greedily by IoU; the threshold is ours — the thesis reports no detection score).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nyud.baselines.extent.completion import PLANE_CLASSES, plane_class_of


def floor_plan_iou(result, rotation_room: np.ndarray, floor_height: float, rgb_rotation: np.ndarray,
                   rgb_centre: np.ndarray, plan: np.ndarray, resolution: float) -> float:
    """IoU of the completed interior and the true floor plan over our top-down cells."""
    grid = result.floor_grid
    h, w = grid.shape
    rows, cols = np.mgrid[:h, :w]
    xy = np.stack([grid.x0 + (cols + 0.5) * grid.step, grid.y0 + (rows + 0.5) * grid.step], axis=-1)
    room = np.concatenate([xy, np.full((h, w, 1), floor_height)], axis=-1)  # z back to the camera's origin
    cam = room @ np.asarray(rotation_room, np.float64)                     # R^T p, row vectors
    world = cam @ np.asarray(rgb_rotation, np.float64).T + np.asarray(rgb_centre, np.float64)
    pr = np.floor(world[..., 2] / resolution).astype(np.int64)
    pc = np.floor(world[..., 0] / resolution).astype(np.int64)
    ok = (pr >= 0) & (pr < plan.shape[0]) & (pc >= 0) & (pc < plan.shape[1])
    truth = np.zeros((h, w), dtype=bool)
    truth[ok] = plan[pr[ok], pc[ok]] > 0
    pred = result.floor_plan
    union = (truth | pred).sum()
    return float((truth & pred).sum() / union) if union else float("nan")


def true_plane_labels(object_ids: np.ndarray, world_points: np.ndarray, object_planes: dict[int, np.ndarray],
                      *, tolerance: float = 0.01) -> np.ndarray:
    """The true planar face each pixel shows: int32 ``(H, W)``, ``0`` = none.

    ``object_planes[o]`` is an ``(F, 4)`` array of object ``o``'s faces ``[n_x, n_y, n_z, d]``
    (``n . p = d``, world frame). A pixel of object ``o`` at world point ``p`` shows the face
    nearest ``p`` if ``|n . p - d| <= tolerance`` metres, else no face (a curved surface); faces
    are numbered ``1, 2, ...`` over the objects in increasing id order.
    """
    labels = np.zeros(object_ids.shape, dtype=np.int32)
    first = 1
    for oid in sorted(object_planes):
        faces = np.asarray(object_planes[oid], np.float64).reshape(-1, 4)
        mask = (object_ids == oid) & np.all(np.isfinite(world_points), axis=-1)
        if len(faces) and mask.any():
            residual = np.abs(world_points[mask] @ faces[:, :3].T - faces[:, 3])
            nearest = residual.argmin(axis=1)
            on_face = residual[np.arange(len(nearest)), nearest] <= tolerance
            labels[mask] = np.where(on_face, first + nearest, 0)
        first += len(faces)
    return labels


def true_plane_components(labels: np.ndarray, *, min_points: int) -> list[np.ndarray]:
    """The true planes of a (stride-sampled) face-label image: each face's 8-connected
    components with more than ``min_points`` pixels, as flat pixel indices."""
    from scipy import ndimage

    out = []
    for face in np.unique(labels[labels > 0]):
        comp, count = ndimage.label(labels == face, structure=np.ones((3, 3)))
        sizes = np.bincount(comp.ravel(), minlength=count + 1)
        out.extend(np.flatnonzero(comp.ravel() == c) for c in range(1, count + 1) if sizes[c] > min_points)
    return out


@dataclass(frozen=True)
class PlaneDetectionScore:
    detected: int
    true: int
    matched: int

    @property
    def precision(self) -> float:
        return self.matched / self.detected if self.detected else float("nan")

    @property
    def recall(self) -> float:
        return self.matched / self.true if self.true else float("nan")


def match_planes(detected: list[np.ndarray], true: list[np.ndarray], *, min_iou: float = 0.5) -> PlaneDetectionScore:
    """One-to-one matching of detected and true planes (sets of flat pixel indices) by IoU,
    greedily from the highest IoU, pairs with IoU below ``min_iou`` never matched."""
    pairs = []
    for i, d in enumerate(detected):
        for j, t in enumerate(true):
            inter = np.intersect1d(d, t, assume_unique=True).size
            if inter:
                iou = inter / (d.size + t.size - inter)
                if iou >= min_iou:
                    pairs.append((iou, i, j))
    used_d, used_t = set(), set()
    for _, i, j in sorted(pairs, reverse=True):
        if i not in used_d and j not in used_t:
            used_d.add(i)
            used_t.add(j)
    return PlaneDetectionScore(len(detected), len(true), len(used_d))


def frame_world_points(depth_rgb: np.ndarray, intrinsics, rotation: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """World points ``(H, W, 3)`` of a pinhole depth map (NaN where no depth)."""
    from nyud.baselines.geometry.pointcloud import backproject

    cam = backproject(np.asarray(depth_rgb, np.float32), intrinsics).astype(np.float64)
    return cam @ np.asarray(rotation, np.float64).T + np.asarray(centre, np.float64)


def object_face_planes(scene: dict) -> dict[int, np.ndarray]:
    """``{object_id: (F, 4)}`` faces ``[n, d]`` of the planes listed in a synth ``scene.json``."""
    return {int(o["object_id"]): np.array([[*pl["normal"], pl["offset"]] for pl in o.get("planes", [])],
                                          np.float64).reshape(-1, 4)
            for o in scene["objects"]}


def main(argv: list[str] | None = None) -> int:
    from nyud.baselines.extent.completion import (
        CompletionConfig,
        complete_frame,
        frame_planes,
        rule_classes,
    )
    from nyud.baselines.geometry.pointcloud import frame_depth
    from nyud.baselines.geometry.scene import analyse_frame
    from nyud.capture.frames import list_frame_ids, read_camera, read_extracted_frame

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("synth", type=Path)
    parser.add_argument("frames", type=Path)
    parser.add_argument("--frames-limit", type=int, default=0)
    parser.add_argument("--train-scenes", type=int, default=1,
                        help="scenes whose planes train the random forest (the rest test it)")
    args = parser.parse_args(argv)
    camera = read_camera(args.frames)
    config = CompletionConfig()
    ious, correct, total = [], 0, 0
    detection = PlaneDetectionScore(0, 0, 0)
    ids = list_frame_ids(args.frames)[: args.frames_limit or None]
    scenes = sorted({fid.split("/", 1)[0] for fid in ids})
    train_scenes = set(scenes[: args.train_scenes])
    rf_rows: list[tuple[bool, np.ndarray, int]] = []  # (train?, features, true class)
    for fid in ids:
        scene, stem = fid.split("/", 1)
        truth_dir = args.synth / "truth" / scene
        info = json.loads((truth_dir / f"{stem}.json").read_text())
        objects = {v["object_id"]: v["class"] for v in info["objects"].values()}
        ids_map = np.load(truth_dir / f"{stem}.npz")["object_ids"]
        plan_file = np.load(truth_dir / "floorplan.npz")
        frame = read_extracted_frame(args.frames, fid)
        geometry = analyse_frame(frame, camera)
        result = complete_frame(frame_depth(frame), camera.rgb, geometry, rule_classes, config)
        iou = floor_plan_iou(result, geometry.alignment.rotation, geometry.floor_height,
                             np.asarray(info["rgb_pose"]["rotation"]), np.asarray(info["rgb_pose"]["centre"]),
                             plan_file["object_ids"], float(np.ravel(plan_file["resolution"])[0]))
        fp = frame_planes(geometry, config)
        predicted = rule_classes(fp.features) if fp.planes else []
        scene_json = json.loads((truth_dir / "scene.json").read_text())
        truth_npz = np.load(truth_dir / f"{stem}.npz")
        world = frame_world_points(truth_npz["depth_rgb"], camera.rgb, np.asarray(info["rgb_pose"]["rotation"]),
                                   np.asarray(info["rgb_pose"]["centre"]))
        faces = true_plane_labels(ids_map, world, object_face_planes(scene_json))
        s = config.stride
        small = faces[::s, ::s]
        true_planes = true_plane_components(small, min_points=config.min_points)
        width = small.shape[1]
        found = [(fp.rows[p.points] // s) * width + fp.cols[p.points] // s for p in fp.planes]
        score = match_planes([np.unique(f) for f in found], true_planes)
        detection = PlaneDetectionScore(detection.detected + score.detected, detection.true + score.true,
                                        detection.matched + score.matched)
        for index, (plane, k) in enumerate(zip(fp.planes, predicted)):
            owner = ids_map[fp.rows[plane.points], fp.cols[plane.points]]
            owner = owner[owner > 0]
            if owner.size == 0:
                continue
            true_class = plane_class_of(objects.get(int(np.bincount(owner).argmax()), ""))
            correct += int(true_class == k)
            total += 1
            rf_rows.append((scene in train_scenes, fp.features[index], true_class))
        ious.append(iou)
        print(f"{fid}: floor-plan IoU {iou:.3f}, planes {len(fp.planes)} (true {score.true}, matched "
              f"{score.matched}), classes {[PLANE_CLASSES[k] for k in predicted]}")
    print(f"mean floor-plan IoU over {len(ious)} frames: {np.nanmean(ious):.3f}; "
          f"plane classification accuracy (rule classes): {correct}/{total} = {correct / max(total, 1):.3f}")
    print(f"plane detection (IoU >= 0.5 with a true face component of > {config.min_points} points at "
          f"stride {config.stride}): precision {detection.matched}/{detection.detected} = {detection.precision:.3f}, "
          f"recall {detection.matched}/{detection.true} = {detection.recall:.3f}")
    train = [(f, y) for is_train, f, y in rf_rows if is_train]
    test = [(f, y) for is_train, f, y in rf_rows if not is_train]
    if train and test:
        from sklearn.ensemble import RandomForestClassifier

        forest = RandomForestClassifier(n_estimators=100, random_state=0)
        forest.fit(np.array([f for f, _ in train]), np.array([y for _, y in train]))
        predicted = forest.predict(np.array([f for f, _ in test]))
        truth = np.array([y for _, y in test])
        print(f"random forest (trained on {len(train)} planes of {sorted(train_scenes)}): "
              f"{int((predicted == truth).sum())}/{len(truth)} = {float(np.mean(predicted == truth)):.3f} "
              f"on the {len(truth)} planes of the other scenes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
