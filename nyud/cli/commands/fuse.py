"""``nyud fuse SYNTH_OUT SCENE -o DIR``: fuse a synthetic scene's depth sequence (thesis 8.1, 8.4).

Reads the raw Kinect depth frames of one scene of a ``nyud synth`` output (undistorted and
converted to metres with the capture's calibration, as ``nyud extract`` does), fuses them into a
world-frame TSDF with the true poses (``truth/<scene>/poses.json``) or with poses tracked by ICP
(``--poses icp``), and writes::

    DIR/volume.npz       tsdf, weight (float32, (R, R, R), [x, y, z]), states (int8: 1 occupied,
                         0 free, -1 unknown), origin, voxel
    DIR/mesh.ply         the fused surface (marching cubes)
    DIR/report.json      frames, poses, timings, pose errors (icp), accuracy and structure
                         coverage against the true scene (baselines/extent/scene_fusion.py)

With ``--augment`` it also runs the chapter's scene boundary, plane extension and volume
augmentation (sections 8.3.6-8.4) and writes ``augmented.npz``, ``augmented.ply`` and the
floor-plan IoU against the true floor plan into the report.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from nyud.errors import InputFormatError, UserError


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "fuse", help="fuse a synthetic scene's depth sequence into a TSDF volume and mesh (thesis 8.1, 8.4)",
        description=__doc__.split("\n\n", 1)[1].split("\n\n")[0].replace("\n", " "))
    parser.add_argument("synth", type=Path, help="folder written by nyud synth")
    parser.add_argument("scene", help="scene id (e.g. bedroom_0001)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="output folder (created)")
    parser.add_argument("--voxel", type=float, default=0.04, help="voxel size in metres (default 0.04)")
    parser.add_argument("--poses", choices=("truth", "icp"), default="truth",
                        help="true capture poses, or frame-to-frame point-to-plane ICP from the first true pose")
    parser.add_argument("--every", type=int, default=1, help="fuse every K-th depth frame (default 1)")
    parser.add_argument("--max-frames", type=int, default=0, help="at most N frames (default all)")
    parser.add_argument("--augment", action="store_true",
                        help="also complete the scene boundary and planes and augment the volume (8.3.6-8.4)")
    parser.add_argument("--unknown-only", action="store_true",
                        help="augmentation writes only never-observed voxels (ours; the thesis writes every voxel met)")
    parser.set_defaults(func=run)


def read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError, RecursionError) as exc:
        raise InputFormatError(f"unreadable JSON ({exc.__class__.__name__})", path=path) from None


def depth_sequence(synth: Path, scene: str, camera, *, every: int = 1, max_frames: int = 0):
    """``(names, depths in metres (undistorted, NaN = none), true poses)`` of a scene's depth frames."""
    from nyud import rawdump
    from nyud.capture.registration import depth_noise_mask, undistort_raw_depth

    folder = synth / "scenes" / scene
    if not folder.is_dir():
        raise UserError("no such scene in the synthetic capture", path=folder)
    poses = read_json(synth / "truth" / scene / "poses.json")
    names = sorted(n for n in os.listdir(folder) if n.startswith("d-") and n.endswith(".pgm"))[:: max(every, 1)]
    if max_frames:
        names = names[:max_frames]
    if not names:
        raise UserError("the scene has no depth frames", path=folder)
    depths, true_poses = [], []
    for name in names:
        raw = rawdump.read_depth_pgm(folder / name)
        undistorted = undistort_raw_depth(raw, camera.depth, depth_noise_mask(raw, camera.depth))
        depths.append(camera.raw_to_metres(undistorted))
        try:
            entry = poses[name]
            true_poses.append((np.asarray(entry["rotation"], np.float64), np.asarray(entry["centre"], np.float64)))
        except (KeyError, TypeError) as exc:
            raise InputFormatError("no true pose for a depth frame", path=synth / "truth" / scene / "poses.json",
                                   field=name, got=str(exc)) from None
    return names, depths, true_poses


def scene_meshes(synth: Path, scene_id: str):
    """``(all part meshes, structure part meshes)`` of the scene, world frame."""
    from nyud.synth.geometry import mesh_of
    from nyud.synth.scene import build_scene

    specs = read_json(synth / "scenes.json")["scenes"]
    spec = next((s for s in specs if s["id"] == scene_id), None)
    if spec is None:
        raise InputFormatError("no such scene", path=synth / "scenes.json", field="scenes", got=scene_id)
    scene = build_scene(scene_id, spec["type"], spec["seed"])
    meshes, structure = [], []
    for obj in scene.objects:
        for part in obj.parts:
            v, t = mesh_of([part])
            meshes.append((v, t))
            if obj.name in ("floor", "wall", "ceiling"):
                structure.append((v, t))
    return meshes, structure


def write_mesh(path: Path, mesh) -> None:
    """A PLY of an open3d mesh, written atomically."""
    import open3d as o3d

    from nyud.io import atomic_write_bytes

    with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
        scratch = Path(tmp) / "mesh.ply"
        if not o3d.io.write_triangle_mesh(str(scratch), mesh, write_ascii=False):
            raise UserError("could not write the mesh", path=path)
        atomic_write_bytes(path, scratch.read_bytes())


def run(args) -> int:
    from nyud.baselines.extent import scene_fusion as sf
    from nyud.baselines.geometry.tsdf import Intrinsics, fuse_sequence
    from nyud.io import atomic_write_bytes, atomic_write_text, npz_bytes
    from nyud.synth.extent import synth_camera

    if args.voxel <= 0 or args.voxel > 1:
        raise UserError("--voxel must be in (0, 1] metres", field="--voxel", got=args.voxel)
    if not (args.synth / "scenes.json").is_file():
        raise UserError("not a nyud synth output (no scenes.json)", path=args.synth)
    camera = synth_camera(args.synth)
    scene = read_json(args.synth / "truth" / args.scene / "scene.json")
    room = scene["room"]
    t0 = time.perf_counter()
    names, depths, true_poses = depth_sequence(args.synth, args.scene, camera, every=args.every,
                                               max_frames=args.max_frames)
    h, w = depths[0].shape
    d = camera.depth
    intr = Intrinsics(d.fx, d.fy, d.cx, d.cy, w, h)
    report: dict = {"scene": args.scene, "frames": len(names), "first": names[0], "last": names[-1],
                    "poses": args.poses, "voxel": args.voxel}
    t1 = time.perf_counter()
    if args.poses == "icp":
        poses = sf.track_icp(depths, intr, true_poses[0])
        dist, angle = sf.pose_errors(poses, true_poses)
        report["pose_error"] = {"final_position_m": float(dist[-1]), "max_position_m": float(dist.max()),
                                "final_rotation_deg": float(angle[-1]), "max_rotation_deg": float(angle.max())}
    else:
        poses = true_poses
    t2 = time.perf_counter()
    spec = sf.room_volume_spec(room["rects"], room["height"], args.voxel)
    volume = fuse_sequence(depths, poses, intr, spec)
    t3 = time.perf_counter()
    args.output.mkdir(parents=True, exist_ok=True)
    tsdf, weight = volume.tsdf_and_weight()
    states = volume.states()
    atomic_write_bytes(args.output / "volume.npz", npz_bytes(
        {"tsdf": tsdf.astype(np.float32), "weight": weight.astype(np.float32), "states": states,
         "origin": np.asarray(spec.origin), "voxel": np.asarray(spec.voxel)}))
    mesh = volume.mesh()
    write_mesh(args.output / "mesh.ply", mesh)
    meshes, structure = scene_meshes(args.synth, args.scene)
    report["fused"] = sf.surface_report(mesh, meshes, structure, spec.voxel)
    report["volume"] = {"resolution": spec.resolution, "origin": list(spec.origin),
                        "occupied": int((states == 1).sum()), "free": int((states == 0).sum()),
                        "unknown": int((states == -1).sum())}
    report["seconds"] = {"read": t1 - t0, "track": t2 - t1, "fuse": t3 - t2}
    if args.augment:
        t4 = time.perf_counter()
        aug = sf.augment_scene(volume, unknown_only=args.unknown_only)
        out_volume = sf.augmented_volume(volume, aug)
        report["seconds"]["augment"] = time.perf_counter() - t4
        plan_file = np.load(args.synth / "truth" / args.scene / "floorplan.npz")
        iou = sf.floor_plan_iou(aug, plan_file["object_ids"], float(np.ravel(plan_file["resolution"])[0]))
        atomic_write_bytes(args.output / "augmented.npz", npz_bytes(
            {"tsdf": aug.tsdf.astype(np.float32), "weight": aug.weight.astype(np.float32),
             "floor_plan": aug.floor_plan, "floor_plan_observed": aug.floor_plan_observed,
             "origin": np.asarray(spec.origin), "voxel": np.asarray(spec.voxel)}))
        aug_mesh = out_volume.mesh()
        write_mesh(args.output / "augmented.ply", aug_mesh)
        report["augmented"] = {**sf.surface_report(aug_mesh, meshes, structure, spec.voxel),
                               "floor_plan_iou": iou, "planes": aug.planes, "internal_planes": aug.internal_planes,
                               "boundary_voxels": aug.boundary_voxels, "plane_voxels": aug.plane_voxels,
                               "unknown_only": bool(args.unknown_only), **aug.info}
    atomic_write_text(args.output / "report.json", json.dumps(report, indent=1, sort_keys=True) + "\n")
    fused = report["fused"]
    line = (f"fused {len(names)} frame(s) of {args.scene} ({args.poses} poses) at {spec.voxel * 100:g} cm "
            f"({spec.resolution}^3 voxels) in {t3 - t2:.1f} s: surface accuracy median "
            f"{fused.get('accuracy_median', float('nan')) * 100:.1f} cm, structure coverage "
            f"{fused['structure_coverage'] * 100:.1f} %")
    print(line)
    if "pose_error" in report:
        pe = report["pose_error"]
        print(f"ICP drift: final {pe['final_position_m'] * 100:.1f} cm / {pe['final_rotation_deg']:.2f} deg")
    if args.augment:
        a = report["augmented"]
        print(f"augmented: floor-plan IoU {a['floor_plan_iou']:.3f}, structure coverage "
              f"{a['structure_coverage'] * 100:.1f} % (accuracy median {a.get('accuracy_median', float('nan')) * 100:.1f} cm), "
              f"{a['internal_planes']} internal plane(s) extended")
    print(f"wrote {args.output}/volume.npz, mesh.ply, report.json" + (", augmented.npz, augmented.ply" if args.augment else ""))
    return 0
