"""Shared helpers for the leaderboard tests (imported, holds no tests): fabricated result
records and a fake dataset store.
Everything here is a TEST FIXTURE: the numbers are made up to exercise the code and are never
used by the demo or shown as results of any method.
"""

from __future__ import annotations

import copy

from nyud.errors import DatasetError

FIXTURE_HASH = "sha256:" + "ab" * 32


def make_result(method: str = "support-lp", task: str = "support", *, metrics: dict | None = None,
                per_image: dict | None = None, split_set: str = "default", config: dict | None = None,
                dataset: str = "fixture", version: str = "1.0.0", content_hash: str = FIXTURE_HASH,
                scored_at: str = "2026-01-02T03:04:05Z", **extra) -> dict:
    """A ``nyud.result/1`` record with fabricated metric values (test fixture)."""
    if metrics is None:
        metrics = {"support_type_agnostic": 0.5, "support_type_aware": 0.25}
    if per_image is None:
        per_image = {"scene_0001/d-1.0-1": {key: value for key, value in metrics.items()
                                             if isinstance(value, float)}}
    result = {
        "schema": "nyud.result/1", "method": method, "config": config or {}, "task": task,
        "dataset": {"name": dataset, "version": version, "content_hash": content_hash},
        "split": "test", "split_set": split_set, "metrics": copy.deepcopy(metrics),
        "per_image": copy.deepcopy(per_image), "nyud_version": "0.1.0", "scored_at": scored_at,
    }
    result.update(extra)
    return result


class FakeDataset:
    def __init__(self, name: str, version: str, content_hash: str):
        self.name, self.version, self.content_hash = name, version, content_hash


class FakeDatasetStore:
    """Stands in for ``nyud.store.DatasetStore`` (only ``open`` and ``versions``)."""

    def __init__(self, datasets: dict[tuple[str, str], str] | None = None, root: str = "fake-store"):
        self.datasets = {("fixture", "1.0.0"): FIXTURE_HASH} if datasets is None else datasets
        self.root = root

    def open(self, name: str, version: str) -> FakeDataset:
        if (name, version) not in self.datasets:
            raise DatasetError(f"no dataset {name}@{version}", path=self.root)
        return FakeDataset(name, version, self.datasets[(name, version)])

    def versions(self, name: str) -> list[str]:
        return sorted(v for n, v in self.datasets if n == name)


def make_tiny_store(root):
    """A real dataset store at ``root`` with ``tiny@1.0.0``: one 60x80 frame, a cup on a table
    on the floor, as test split (the real parts, not fabricated numbers)."""
    import numpy as np

    from nyud.records import Annotation, Frame, SupportRelation
    from nyud.store import DatasetStore

    labels = np.zeros((60, 80), np.uint16)
    labels[40:, :] = 1          # floor
    labels[20:40, 20:60] = 2    # table, on the floor
    labels[12:20, 30:40] = 3    # cup, on the table
    instances = (labels > 0).astype(np.uint16)
    annotation = Annotation(labels, instances, ("floor", "table", "cup"), support=(
        SupportRelation((2, 1), (1, 1), 1), SupportRelation((3, 1), (2, 1), 1)), frame_id="room_0001/d-1.0-1")
    frame = Frame(rgb=np.full((60, 80, 3), 90, np.uint8), depth=np.full((60, 80), 2.0, np.float32),
                  frame_id="room_0001/d-1.0-1", scene_id="room_0001", scene_type="room")
    store = DatasetStore(root)
    with store.create("tiny", "1.0.0", names=("floor", "table", "cup")) as writer:
        writer.add_frame(frame, annotation)
        writer.set_splits({"default": {"train": [], "test": [frame.frame_id]}})
    return store
