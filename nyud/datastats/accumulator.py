"""Mergeable dataset statistics: ``update`` per frame, ``merge`` partial results, ``compute``.

Every field is a sum (counts, histograms, per-key counters), so statistics computed on any
partition of the frames and merged equal one pass over all of them, exactly (integers only).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from nyud.datastats.frame import DEPTH_BINS, MAX_CHAIN, REGION_SIZE_BINS, FrameStats

#: state fields and how two partial results combine (all by summation)
_ARRAY_STATE = ("class_pixels", "class_frames", "region_sizes", "depth_histogram", "support_types",
                "chain_depths", "max_chain_frames")
_COUNTER_STATE = ("objects_per_frame", "frames_per_scene", "frames_per_type")
_INT_STATE = ("frames", "labelled_frames", "support_frames", "depth_missing", "depth_pixels")


@dataclass
class DatasetStatistics:
    """Running statistics of a dataset in one class set.

    Parameters
    ----------
    class_names
        The reported class set's names (label ``k`` = ``class_names[k - 1]``; 0 = unlabelled).
    """

    class_names: tuple[str, ...]
    frames: int = 0
    labelled_frames: int = 0
    support_frames: int = 0
    depth_missing: int = 0
    depth_pixels: int = 0
    class_pixels: np.ndarray = field(default=None)
    class_frames: np.ndarray = field(default=None)  # frames in which each class occurs (index 0: any unlabelled)
    region_sizes: np.ndarray = field(default=None)
    depth_histogram: np.ndarray = field(default=None)
    support_types: np.ndarray = field(default=None)
    chain_depths: np.ndarray = field(default=None)
    max_chain_frames: np.ndarray = field(default=None)  # frames whose longest chain has depth d
    objects_per_frame: Counter = field(default_factory=Counter)  # objects -> frames
    frames_per_scene: Counter = field(default_factory=Counter)
    frames_per_type: Counter = field(default_factory=Counter)
    scene_types: dict = field(default_factory=dict)  # scene id -> type

    def __post_init__(self) -> None:
        self.class_names = tuple(self.class_names)
        k = len(self.class_names) + 1
        shapes = {"class_pixels": k, "class_frames": k, "region_sizes": len(REGION_SIZE_BINS),
                  "depth_histogram": len(DEPTH_BINS) - 1, "support_types": 3, "chain_depths": MAX_CHAIN + 1,
                  "max_chain_frames": MAX_CHAIN + 1}
        for name, n in shapes.items():
            if getattr(self, name) is None:
                setattr(self, name, np.zeros(n, np.int64))

    # -- accumulation ---------------------------------------------------------------------------
    def update(self, stats: FrameStats) -> DatasetStatistics:
        """Add one frame (its label map must be in this accumulator's class set)."""
        if len(stats.class_pixels) != len(self.class_pixels):
            raise ValueError(f"frame {stats.frame_id!r} has {len(stats.class_pixels) - 1} classes, "
                             f"expected {len(self.class_pixels) - 1}")
        self.frames += 1
        labelled = int(stats.class_pixels[1:].sum()) > 0
        self.labelled_frames += labelled
        self.class_pixels += stats.class_pixels
        self.class_frames += stats.class_pixels > 0
        self.region_sizes += stats.region_sizes
        self.depth_missing += stats.depth_missing
        self.depth_pixels += stats.depth_pixels
        self.depth_histogram += stats.depth_histogram
        if stats.objects is not None and labelled:
            self.objects_per_frame[stats.objects] += 1
        if stats.has_support:
            self.support_frames += 1
            self.support_types += stats.support_types
            self.chain_depths += stats.chain_depths
            self.max_chain_frames[stats.max_chain] += 1
        if stats.scene_id:
            self.frames_per_scene[stats.scene_id] += 1
            self.scene_types[stats.scene_id] = stats.scene_type
        if stats.scene_type:
            self.frames_per_type[stats.scene_type] += 1
        return self

    def merge(self, other: DatasetStatistics) -> DatasetStatistics:
        """Add another partial result (same class set); returns ``self``."""
        if other.class_names != self.class_names:
            raise ValueError("cannot merge statistics of different class sets")
        for name in _INT_STATE:
            setattr(self, name, getattr(self, name) + getattr(other, name))
        for name in _ARRAY_STATE:
            setattr(self, name, getattr(self, name) + getattr(other, name))
        for name in _COUNTER_STATE:
            getattr(self, name).update(getattr(other, name))
        self.scene_types.update(other.scene_types)
        return self

    # -- state (JSON, for dask and for files) ---------------------------------------------------
    def state(self) -> dict:
        """Plain JSON-able state; :meth:`from_state` rebuilds an equal accumulator."""
        out = {"class_names": list(self.class_names), "scene_types": dict(sorted(self.scene_types.items()))}
        out.update({n: int(getattr(self, n)) for n in _INT_STATE})
        out.update({n: getattr(self, n).tolist() for n in _ARRAY_STATE})
        out.update({n: {str(k): int(v) for k, v in sorted(getattr(self, n).items())} for n in _COUNTER_STATE})
        return out

    @classmethod
    def from_state(cls, state: dict) -> DatasetStatistics:
        acc = cls(tuple(state["class_names"]))
        for n in _INT_STATE:
            setattr(acc, n, int(state[n]))
        for n in _ARRAY_STATE:
            setattr(acc, n, np.asarray(state[n], np.int64))
        acc.objects_per_frame = Counter({int(k): int(v) for k, v in state["objects_per_frame"].items()})
        acc.frames_per_scene = Counter({k: int(v) for k, v in state["frames_per_scene"].items()})
        acc.frames_per_type = Counter({k: int(v) for k, v in state["frames_per_type"].items()})
        acc.scene_types = dict(state["scene_types"])
        return acc

    # -- results --------------------------------------------------------------------------------
    def compute(self) -> dict:
        """The statistics as a JSON-able dict (shares in [0, 1]; see docs/dataset-statistics.md)."""
        total = int(self.class_pixels.sum())
        labelled = int(self.class_pixels[1:].sum())
        objects = np.array(sorted(self.objects_per_frame.elements()), np.int64)
        scenes_per_type = Counter(self.scene_types.values())
        frames_per_scene = np.array(list(self.frames_per_scene.values()), np.int64)
        rel = int(self.support_types.sum())
        return {
            "frames": self.frames,
            "labelled_frames": self.labelled_frames,
            "scenes": len(self.frames_per_scene),
            "frames_per_scene": {"mean": _mean(frames_per_scene), "max": int(frames_per_scene.max(initial=0))},
            "scene_types": {t: {"scenes": int(scenes_per_type.get(t, 0)), "frames": int(n)}
                            for t, n in sorted(self.frames_per_type.items(), key=lambda kv: (-kv[1], kv[0]))},
            "class_names": list(self.class_names),
            "class_pixels": self.class_pixels.tolist(),
            "class_share": _shares(self.class_pixels[1:], labelled),
            "class_frames": self.class_frames[1:].tolist(),
            "unlabelled_share": self.class_pixels[0] / total if total else None,
            "objects_per_image": ({"mean": _mean(objects), "median": float(np.median(objects)) if objects.size else None,
                                  "min": int(objects.min()), "max": int(objects.max()),
                                  "frames": int(objects.size),
                                  "histogram": {str(k): int(v) for k, v in sorted(self.objects_per_frame.items())}}
                                 if objects.size else None),
            "region_sizes": {"bins": REGION_SIZE_BINS.tolist(), "counts": self.region_sizes.tolist()},
            "depth": ({"missing_share": self.depth_missing / self.depth_pixels, "bins": DEPTH_BINS.tolist(),
                       "histogram": self.depth_histogram.tolist()} if self.depth_pixels else None),
            "support": ({"frames": self.support_frames, "relations": rel,
                         "from_below": int(self.support_types[0]), "from_behind": int(self.support_types[1]),
                         "hidden_supporter": int(self.support_types[2]),
                         "chain_depths": self.chain_depths.tolist(),
                         "max_chain_per_frame": self.max_chain_frames.tolist(),
                         "frames_with_chain_3": int(self.max_chain_frames[3:].sum())}
                        if self.support_frames else None),
        }


def _mean(values: np.ndarray) -> float | None:
    return float(values.mean()) if values.size else None


def _shares(counts: np.ndarray, total: int) -> list[float]:
    return (counts / total).tolist() if total else [0.0] * len(counts)
