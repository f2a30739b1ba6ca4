"""``--format coco``: COCO instance-segmentation JSON with RLE masks (pycocotools-compatible).

::

    OUT/images/<scene_id>/<depth stem>.png     the RGB images (``file_name`` in the JSON)
    OUT/annotations/instances_all.json         every exported frame
    OUT/annotations/instances_<part>.json      one file per part of the chosen split set

Every region ``(label, instance)`` of a frame (thesis section 3.2.5: "cup1, cup2") becomes one
COCO annotation: ``category_id`` = the label (categories are the dataset's vocabulary, ids
1..C as in the labels, ``supercategory`` the NYU structure class when the name is an NYU
name), ``segmentation`` = the region's mask as compressed RLE made by
``pycocotools.mask.encode`` (column-major run lengths, ``counts`` as a UTF-8 string),
``area`` = its pixel count, ``bbox`` = ``[x, y, width, height]`` of the mask, ``iscrowd`` 0,
plus ``instance`` (the instance number within the class) and ``frame_id`` for traceability.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from nyud.export import DatasetLike, ExportReport, iter_records, prepare_output, select_frames
from nyud.io import atomic_write_bytes, atomic_write_text
from nyud.records import Annotation

STRUCTURE_NAMES = {1: "ground", 2: "structure", 3: "furniture", 4: "prop"}


def categories(names: tuple[str, ...]) -> list[dict]:
    """COCO categories for a vocabulary: id k = label k."""
    from nyud.annotations import vocab
    from nyud.errors import ValidationError

    out = []
    for k, name in enumerate(names, start=1):
        try:
            super_name = STRUCTURE_NAMES[vocab.structure_class(name)]
        except ValidationError:
            super_name = "other"
        out.append({"id": k, "name": name, "supercategory": super_name})
    return out


def region_annotations(annotation: Annotation, *, image_id: int, first_id: int) -> list[dict]:
    """COCO annotations of every region of one frame (ids from ``first_id``)."""
    from pycocotools import mask as mask_utils

    labels, instances = annotation.labels, annotation.instances
    out = []
    for k, key in enumerate(annotation.region_keys()):
        mask = (labels == key.label) & (instances == key.instance)
        rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
        ys, xs = np.nonzero(mask)
        x0, y0 = int(xs.min()), int(ys.min())
        out.append({
            "id": first_id + k, "image_id": image_id, "category_id": int(key.label),
            "segmentation": {"size": [int(s) for s in rle["size"]],
                             "counts": rle["counts"].decode("ascii")},
            "area": int(mask.sum()),
            "bbox": [float(x0), float(y0), float(xs.max() - x0 + 1), float(ys.max() - y0 + 1)],
            "iscrowd": 0, "instance": int(key.instance), "frame_id": annotation.frame_id,
        })
    return out


def export_coco(ds: DatasetLike, out_dir: str | Path, *, split_set: str = "default",
                images: bool = True) -> ExportReport:
    """Write the COCO layout of the module docstring (annotated frames only)."""
    from nyud.export.png import encode_png
    from nyud.progress import track

    out_dir = prepare_output(out_dir)
    report = ExportReport("coco", out_dir)
    ids = select_frames(ds, annotated_only=True)
    image_entries, annotations = [], []
    next_id = 1
    for image_id, (frame, annotation) in enumerate(
            track(iter_records(ds, ids, out_dir), total=len(ids), desc="coco"), start=1):
        scene, _, stem = frame.frame_id.partition("/")
        file_name = f"{scene}/{stem}.png"
        if images:
            atomic_write_bytes(out_dir / "images" / file_name, encode_png(frame.rgb))
        image_entries.append({"id": image_id, "file_name": file_name, "width": frame.width,
                              "height": frame.height, "frame_id": frame.frame_id,
                              "scene_id": frame.scene_id, "scene_type": frame.scene_type})
        regions = region_annotations(annotation, image_id=image_id, first_id=next_id)
        next_id += len(regions)
        annotations.extend(regions)
    info = {"description": f"{getattr(ds, 'ref', 'dataset')} exported by nyud",
            "version": getattr(ds, "version", ""),
            "content_hash": getattr(ds, "content_hash", None)}
    cats = categories(tuple(ds.names))

    def write(name: str, keep: set[str] | None) -> None:
        imgs = [im for im in image_entries if keep is None or im["frame_id"] in keep]
        img_ids = {im["id"] for im in imgs}
        doc = {"info": info, "licenses": [], "images": imgs, "categories": cats,
               "annotations": [a for a in annotations if a["image_id"] in img_ids]}
        path = out_dir / "annotations" / name
        atomic_write_text(path, json.dumps(doc, separators=(",", ":")) + "\n")
        report.files.append(path)

    write("instances_all.json", None)
    for part, members in ds.splits.get(split_set, {}).items():
        write(f"instances_{part}.json", set(members))
    if split_set not in ds.splits:
        report.notes.append(f"no split set '{split_set}': only instances_all.json written")
    report.frames = len(ids)
    return report
