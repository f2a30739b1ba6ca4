"""Train/test data for baselines from the dataset store (``nyud.store``)."""

from __future__ import annotations

from pathlib import Path

from nyud.baselines.interface import DatasetInfo, Sample, TrainingSet


def open_split(root: str | Path, name: str, version: str, split: str = "train",
               split_set: str = "default") -> TrainingSet:
    """The frames of one split of a stored dataset version, read lazily."""
    from nyud.store import DatasetStore

    ds = DatasetStore(root).open(name, version)
    ids = ds.split(split, split_set)

    def load(frame_id: str) -> Sample:
        return Sample(ds.read_frame(frame_id), ds.read_annotation(frame_id))

    info = DatasetInfo(ds.name, ds.version, ds.content_hash, split, split_set)
    return TrainingSet(info=info, camera=ds.camera, names=ds.names, frame_ids=ids, load=load)
