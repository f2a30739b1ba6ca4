"""Label statistics of a ``nyud synth`` preset without rendering its raw dumps.

``nyud synth`` spends nearly all its time rendering the ~30 depth and ~30 RGB frames per second
of every scene's capture; the labels of the labelled frames depend only on the scene, the camera
path and the stream timing. This script replays exactly those parts of
:func:`nyud.synth.generator.generate_scene` (same seeds, same random streams, the same
:func:`~nyud.synth.generator.choose_labelled` frames, the same :func:`~nyud.synth.annotate.annotate_frame`
calls in the same order), paints the LabelMe polygons as ``nyud labelme import`` does (later on
top), and accumulates :mod:`nyud.datastats` statistics, so a 150- or 464-scene preset's label
statistics take minutes instead of hours. ``--check OUT`` compares the annotations with a real
``nyud synth`` output of the same preset and seed (they must be identical).

    python scripts/synth_label_stats.py --preset benchmark --compare nyuv2_test_class13.tgz [-o DIR] [--by-type]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def scene_frames(spec, config):
    """``(frame_id, labels, instances, names, relations)`` of one scene's labelled frames."""
    import cv2

    from nyud.camera import CameraParams
    from nyud.rawdump import format_filename
    from nyud.records import SupportRelation
    from nyud.synth import annotate, rig
    from nyud.synth.generator import (
        BASE_EPOCH,
        _Capture,
        _pose_entry,
        _rays,
        choose_labelled,
        labelled_count,
    )
    from nyud.synth.scene import build_scene

    camera = CameraParams.nyu_v2()
    scene = build_scene(spec.scene_id, spec.scene_type, spec.seed)
    streams = np.random.SeedSequence([spec.seed, 1]).spawn(4)
    rng_path, rng_time, _rng_sensor, rng_notes = (np.random.default_rng(s) for s in streams)
    cap = _Capture(scene, camera, config, rng_path)
    epoch = BASE_EPOCH + spec.index * 3607.0 + float(rng_time.uniform(0, 600))
    poses = {}
    for ev in rig.stream_schedule(rng_time, config.duration, epoch):
        name = format_filename(ev.kind, ev.host_time, ev.device_timestamp)
        if ev.kind == "d":
            poses[name] = _pose_entry(ev, *cap.depth_pose(ev.capture_time))
        elif ev.kind == "r":
            blur = cap.image_motion(ev.capture_time)
            poses[name] = {**_pose_entry(ev, *cap.rgb_pose(ev.capture_time)), "blur_px": float(np.hypot(*blur))}
    out = []
    for depth_name, rgb_name in choose_labelled(poses, labelled_count(config, spec), config.blurred_views):
        r_wr, c_r = cap.rgb_pose(poses[rgb_name]["capture_time"])
        hits = cap.renderer.cast(_rays(camera.rgb, False), r_wr, c_r)
        ids = hits.object_ids
        z_rgb = np.where(ids > 0, hits.z, np.nan).astype(np.float32)
        objects, relations, _names = annotate.annotate_frame(scene, ids, z_rgb, rng_notes)
        rng_notes.integers(0, 60 * 24 * 60)  # the LabelMe date, as _write_labelled draws it
        vocab, keys, canvas = [], {}, np.zeros(ids.shape, np.int32)
        for name, poly, deleted in objects:
            if deleted:
                continue
            cls = name.rstrip("0123456789")
            if cls not in vocab:
                vocab.append(cls)
            key = keys.setdefault(name, (vocab.index(cls) + 1, int(name[len(cls):])))
            cv2.fillPoly(canvas, [np.round(poly).astype(np.int32)], key[0] * 65536 + key[1])
        labels = (canvas // 65536).astype(np.uint16)
        instances = (canvas % 65536).astype(np.uint16)
        rels = [SupportRelation(keys[r["supported"]], keys.get(r["supporter"]) if r["supporter"] else None, r["type"])
                for r in relations if r["supported"] in keys]
        out.append((f"{spec.scene_id}/{depth_name[:-4]}", labels, instances, tuple(vocab), rels, objects))
    return out


def _scene_state(spec, config, classes):
    from nyud.annotations.vocab import map_labels
    from nyud.capture.frames import scene_type_of
    from nyud.datastats import DatasetStatistics, frame_statistics
    from nyud.datastats.sources import class_set_names

    acc = DatasetStatistics(class_set_names(classes))
    shows = {}
    for frame_id, labels, instances, vocab, rels, _objects in scene_frames(spec, config):
        scene_id = frame_id.partition("/")[0]
        mapped = map_labels(labels, vocab, to=classes, unknown=0)
        shows[frame_id] = sorted({int(c) for c in np.unique(mapped)} - {0})
        acc.update(frame_statistics(labels, classes=mapped,
                                    num_classes=len(acc.class_names), instances=instances, support=rels,
                                    frame_id=frame_id, scene_id=scene_id, scene_type=scene_type_of(scene_id)))
    return acc.state(), shows


def _print_split(args, shows: dict, class_names) -> None:
    """The classes each part of the reproduce preset's split set shows (as its build makes it)."""
    from nyud import splits as sp
    from nyud.reproduce import PRESETS

    config = sp.parse_config(PRESETS[args.preset].splits)
    scene_of = {f: f.partition("/")[0] for f in shows}
    made = sp.make_splits(config, sorted(shows), scene_of,
                          classes_of=lambda class_set: {f: set(c) for f, c in shows.items()})[args.split]
    for part, frames in made.items():
        seen = set().union(set(), *(shows[f] for f in frames))
        missing = [class_names[c - 1] for c in range(1, len(class_names) + 1) if c not in seen]
        print(f"split {args.split}/{part}: {len(frames)} frames, {len({scene_of[f] for f in frames})} scenes; "
              f"classes missing: {', '.join(missing) or 'none'}")


def _print_by_type(by_type: dict, reference) -> None:
    """One line per scene type (most frames first): scenes, frames, TV to the reference (a type's
    rooms are not expected to match the whole real set: this shows where a preset's pixels come
    from) and every class's labelled-pixel share."""
    from nyud.datastats.report import comparison

    for name, st in sorted(by_type.items(), key=lambda kv: (-kv[1].frames, kv[0])):
        shares = st.class_pixels[1:] / max(1, int(st.class_pixels[1:].sum()))
        tv = f" TV {comparison(st, reference)['total_variation']:.3f}" if reference is not None else ""
        print(f"type {name}: {len(st.scene_types)} scenes, {st.frames} frames{tv}; "
              + " ".join(f"{c} {100 * v:.1f}" for c, v in zip(st.class_names, shares)))


def main(argv=None) -> int:
    from nyud.datastats import DatasetStatistics
    from nyud.datastats.report import comparison, format_text, write_report
    from nyud.datastats.sources import class_set_names, label_map_statistics
    from nyud.synth.generator import preset_config, scene_specs

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="demo")
    ap.add_argument("--scenes", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--classes", default="nyu13")
    ap.add_argument("--compare", type=Path, default=None)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--check", type=Path, default=None, help="a nyud synth output of the same preset and seed")
    ap.add_argument("-o", "--output", type=Path, default=None)
    ap.add_argument("--by-type", action="store_true",
                    help="also print each scene type's labelled-pixel shares (and TV to --compare)")
    ap.add_argument("--split", default=None,
                    help="print the classes each part of this split set of `nyud reproduce --preset PRESET`'s "
                         "build shows (e.g. default)")
    args = ap.parse_args(argv)
    config = preset_config(args.preset, scenes=args.scenes, seed=args.seed)
    specs = scene_specs(config)
    if args.check is not None:
        import xml.etree.ElementTree as ET

        mismatches = 0
        for spec in specs:
            for frame_id, *_rest, objects in scene_frames(spec, config):
                root = ET.parse(args.check / "labelme" / f"{frame_id}.xml").getroot()
                names = [o.find("name").text for o in root.findall("object")]
                mismatches += names != [o[0] for o in objects]
        print(f"checked {len(specs)} scenes against {args.check}: {mismatches} frames differ")
        return int(mismatches > 0)
    jobs = [(spec, config, args.classes) for spec in specs]
    if args.workers > 1:
        from nyud.parallel import run_jobs

        states = run_jobs(_scene_state, jobs, workers=args.workers, desc="label stats", key="labelstats")
    else:
        states = [_scene_state(*job) for job in jobs]
    acc = DatasetStatistics(class_set_names(args.classes))
    shows, by_type = {}, {}
    for spec, (state, frame_classes) in zip(specs, states):
        scene_stats = DatasetStatistics.from_state(state)
        acc.merge(scene_stats)
        by_type.setdefault(spec.scene_type, DatasetStatistics(class_set_names(args.classes))).merge(scene_stats)
        shows.update(frame_classes)
    if args.split:
        _print_split(args, shows, class_set_names(args.classes))
    reference = label_map_statistics(args.compare, classes=args.classes) if args.compare else None
    if args.by_type:
        _print_by_type(by_type, reference)
    cmp = comparison(acc, reference) if reference is not None else None
    summary = acc.compute()
    print(format_text(summary, cmp, title=f"synth --preset {args.preset} --seed {args.seed} "
                                          f"({config.scenes} scenes; annotations replayed without rendering)"))
    if args.output:
        write_report(args.output, summary, cmp, meta={"dataset": f"synth preset {args.preset}", "source": "replay",
                                                      "split": None, "classes": args.classes,
                                                      "compare_with": str(args.compare) if args.compare else None})
    return 0


if __name__ == "__main__":
    sys.exit(main())
