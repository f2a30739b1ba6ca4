"""Where frames come from: a dataset store version, an annotation folder, real label maps.

Each source yields :class:`~nyud.datastats.frame.FrameStats` one frame at a time; the
``*_statistics`` functions fold them into a :class:`DatasetStatistics`. Store versions can be
split into chunks of frames that run on dask (:func:`dataset_statistics` with ``workers``); the
chunks' accumulators merge exactly.
"""

from __future__ import annotations

import tarfile
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from nyud.datastats.accumulator import DatasetStatistics
from nyud.datastats.frame import FrameStats, frame_statistics
from nyud.errors import InputFormatError, UserError

#: class sets ``nyud stats --classes`` reports in
CLASS_SETS = ("nyu13", "nyu40", "structure")


def class_set_names(classes: str) -> tuple[str, ...]:
    """Names of the reported class set (``nyu13``, ``nyu40`` or ``structure``)."""
    if classes == "structure":
        return ("floor", "structure", "furniture", "prop")
    if classes not in CLASS_SETS:
        raise UserError("unknown class set", field="classes", expected=CLASS_SETS, got=classes)
    from nyud.annotations.vocab import class_names

    return class_names(classes)


def annotation_stats(annotation, classes: str, *, depth: np.ndarray | None = None, frame_id: str = "",
                     scene_type: str | None = None) -> FrameStats:
    """:class:`FrameStats` of an :class:`~nyud.records.Annotation` (and optional measured depth)."""
    from nyud.annotations.vocab import map_labels
    from nyud.capture.frames import scene_type_of

    frame_id = frame_id or annotation.frame_id
    scene_id = frame_id.partition("/")[0]
    mapped = map_labels(annotation.labels, annotation.names, to=classes, unknown=0)
    return frame_statistics(annotation.labels, classes=mapped, num_classes=len(class_set_names(classes)),
                            instances=annotation.instances, depth=depth, support=annotation.support,
                            frame_id=frame_id, scene_id=scene_id,
                            scene_type=scene_type if scene_type is not None else scene_type_of(scene_id))


def _store_chunk(root: str, name: str, version: str, frame_ids: Sequence[str], classes: str) -> dict:
    from nyud.store import DatasetStore

    acc = DatasetStatistics(class_set_names(classes))
    with DatasetStore(root).open(name, version) as ds:
        for fid in frame_ids:
            frame = ds.read_frame(fid)
            ann = ds.read_annotation(fid)
            if ann is None:
                acc.update(frame_statistics(np.zeros(frame.depth.shape, np.uint16), num_classes=len(acc.class_names),
                                            depth=frame.depth, frame_id=fid, scene_id=frame.scene_id,
                                            scene_type=frame.scene_type))
            else:
                acc.update(annotation_stats(ann, classes, depth=frame.depth, frame_id=fid,
                                            scene_type=frame.scene_type))
    return acc.state()


def dataset_statistics(root: str | Path, name: str, version: str, *, split: str | None = None,
                       split_set: str = "default", classes: str = "nyu13", workers: int = 1,
                       scheduler: str | None = None, chunk: int = 64) -> DatasetStatistics:
    """Statistics of a store version's frames (all, or one split part), frame by frame.

    With ``workers > 1`` or a ``scheduler`` the frames run in chunks of ``chunk`` frames on dask
    (:func:`nyud.parallel.run_jobs`); the result does not depend on the partition.
    """
    from nyud import progress
    from nyud.store import DatasetStore

    with DatasetStore(root).open(name, version) as ds:
        ids = list(ds.split(split, split_set)) if split else list(ds.frame_ids)
        version = ds.version
    chunks = [ids[i:i + chunk] for i in range(0, len(ids), chunk)]
    jobs = [(str(root), name, version, c, classes) for c in chunks]
    if scheduler is None and workers <= 1:
        states = [_store_chunk(*job) for job in progress.track(jobs, total=len(jobs), desc="stats")]
    else:
        from nyud.parallel import run_jobs

        states = run_jobs(_store_chunk, jobs, workers=workers, scheduler=scheduler, desc="stats", key="stats")
    acc = DatasetStatistics(class_set_names(classes))
    for state in states:
        acc.merge(DatasetStatistics.from_state(state))
    return acc


def annotation_folder_statistics(folder: str | Path, *, classes: str = "nyu13",
                                 frame_ids: Sequence[str] | None = None) -> DatasetStatistics:
    """Statistics of an annotation folder (``nyud labelme import`` output): labels and support only."""
    from nyud.annotations.io import frame_ids as folder_frame_ids
    from nyud.annotations.io import read_annotation

    acc = DatasetStatistics(class_set_names(classes))
    for fid in (folder_frame_ids(folder) if frame_ids is None else frame_ids):
        acc.update(annotation_stats(read_annotation(folder, fid), classes, frame_id=fid))
    return acc


def iter_label_maps(path: str | Path) -> Iterator[tuple[str, np.ndarray]]:
    """``(name, labels)`` of every PNG label map in a folder (recursively) or a ``.tgz``/``.tar``.

    Raises
    ------
    InputFormatError
        A file that is not a readable single-channel PNG, naming it.
    """
    import cv2

    path = Path(path)

    def decode(data: bytes, where: str) -> np.ndarray:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
        if image is None or image.ndim != 2:
            raise InputFormatError("not a single-channel PNG label map", path=where, field="image",
                                   expected="8- or 16-bit grayscale PNG",
                                   got="unreadable" if image is None else f"shape {image.shape}")
        return image

    if path.is_dir():
        files = sorted(p for p in path.rglob("*.png") if p.is_file())
        if not files:
            raise InputFormatError("no PNG label maps in the folder", path=path)
        for p in files:
            yield str(p.relative_to(path)), decode(p.read_bytes(), str(p))
        return
    if not path.is_file():
        raise UserError("no such folder or archive of label maps", path=path)
    try:
        with tarfile.open(path) as tar:
            members = sorted((m for m in tar.getmembers() if m.isfile() and m.name.lower().endswith(".png")),
                             key=lambda m: m.name)
            if not members:
                raise InputFormatError("no PNG label maps in the archive", path=path)
            for m in members:
                yield m.name, decode(tar.extractfile(m).read(), f"{path}:{m.name}")
    except (tarfile.TarError, EOFError, OSError) as exc:
        raise InputFormatError(f"unreadable archive ({exc})", path=path) from None


def label_map_statistics(path: str | Path, *, classes: str = "nyu13") -> DatasetStatistics:
    """Statistics of real label maps already in the ``classes`` numbering (0 = unlabelled).

    Such maps (e.g. the 654 NYU V2 test maps ``new_nyu_class13_NNNN.png``) have no instances,
    depth or support: only pixel statistics are filled in.

    Raises
    ------
    InputFormatError
        A map with a value beyond the class set, naming the file.
    """
    names = class_set_names(classes)
    acc = DatasetStatistics(names)
    for name, labels in iter_label_maps(path):
        if int(labels.max()) > len(names):
            raise InputFormatError("label beyond the class set", path=f"{path}:{name}", field="labels",
                                   expected=f"0..{len(names)} ({classes})", got=int(labels.max()))
        acc.update(frame_statistics(labels, num_classes=len(names), frame_id=name))
    return acc


