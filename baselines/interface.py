"""The plugin interface every baseline implements.

A baseline is a class with

- ``name`` (registry key, e.g. ``support-lp``) and ``task`` (a task of the scoring registry,
  :func:`nyud.metrics.tasks.task_names`: the submission kind it produces,
  docs/submission-format.md); ``classes`` names the class set of semantic labels;
- ``Config``: a dataclass of hyper-parameters, every field with a default;
- :meth:`Baseline.fit` on a :class:`TrainingSet` (frames with annotations);
- :meth:`Baseline.predict` on one frame (with the ground-truth region map for region tasks);
- :meth:`Baseline.state` / :meth:`Baseline.set_state`: the trained model as plain picklable
  data, which :mod:`nyud.baselines.artifacts` saves with the dataset version and config.

Third-party packages add a baseline by exposing such a class under the ``nyud.baselines``
entry-point group (:mod:`nyud.baselines.registry`).
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from nyud.camera import CameraParams
from nyud.errors import UserError
from nyud.metrics.tasks import task_names
from nyud.records import Annotation, Frame

#: the scoring tasks a baseline may produce (read from the one task registry)
TASKS = task_names()


@dataclass(frozen=True)
class DatasetInfo:
    """Which dataset version (and split) a model was trained on."""

    name: str
    version: str
    content_hash: str = ""
    split: str = "train"
    split_set: str = "default"

    @property
    def ref(self) -> str:
        return f"{self.name}@{self.version}"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> DatasetInfo:
        return cls(**{k: data[k] for k in ("name", "version", "content_hash", "split", "split_set") if k in data})


@dataclass
class Sample:
    """One frame and its annotation (``None`` when unannotated)."""

    frame: Frame
    annotation: Annotation | None


@dataclass
class TrainingSet:
    """Training frames of one dataset version, read lazily.

    ``load(frame_id) -> Sample`` reads a frame; iterating yields every sample of ``frame_ids``
    in order. Build one from the store with :func:`nyud.baselines.data.open_split` or from
    samples in memory with :meth:`from_samples`.
    """

    info: DatasetInfo
    camera: CameraParams
    names: tuple[str, ...]
    frame_ids: Sequence[str]
    load: Any = field(repr=False, default=None)

    def __iter__(self) -> Iterator[Sample]:
        for fid in self.frame_ids:
            yield self.load(fid)

    def __len__(self) -> int:
        return len(self.frame_ids)

    @classmethod
    def from_samples(cls, samples: Sequence[Sample], camera: CameraParams, *, name: str = "inline",
                     version: str = "0.0.0") -> TrainingSet:
        by_id = {s.frame.frame_id: s for s in samples}
        names = samples[0].annotation.names if samples and samples[0].annotation else ()
        return cls(info=DatasetInfo(name, version), camera=camera, names=tuple(names),
                   frame_ids=list(by_id), load=by_id.__getitem__)


@dataclass
class FramePrediction:
    """A baseline's output for one frame (the fields its task's writer reads).

    ``support``: ``[[supported, supporter, type], ...]`` (region ids of the ground-truth region
    map; supporter -1 = hidden floor; ``[id, 0, 0]`` = the region is floor). ``structure``:
    region id -> class 1..4. ``labels``: an ``(H, W)`` uint16 map for pixel tasks (semantic
    classes, instance region ids, extent 0/1). ``region_classes``: instance region id -> class
    of the declared class set. ``tree``/``tree_stage``: a
    :class:`nyud.metrics.cub.SegmentationTree` and its per-node merge stages (task ``tree``).
    ``occupancy`` (bool) or ``scores`` (float in [0, 1]): the ``(128, 96, 128)`` voxel grid of
    task ``completion``. ``info``: diagnostics (e.g. whether the LP relaxation was tight).
    """

    support: list[list[int]] | None = None
    structure: dict[int, int] | None = None
    labels: np.ndarray | None = None
    region_classes: dict[int, int] | None = None
    #: ``tree`` task: ``{"parent": (R,) int, "stage": (R,) int}``; ``labels`` is then the leaf image (leaf + 1)
    tree: dict | None = None
    occupancy: np.ndarray | None = None
    scores: np.ndarray | None = None
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class BaselineConfig:
    """Base class of baseline configs (a dataclass whose fields all have defaults)."""


class Baseline(ABC):
    """Base class of every baseline (see the module docstring)."""

    name: ClassVar[str] = ""
    task: ClassVar[str] = ""
    #: class set of the labels of semantic (and classed instance) predictions, written to the
    #: submission's manifest (nyud.metrics.classsets.CLASS_SETS)
    classes: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    Config: ClassVar[type] = BaselineConfig
    #: bump when the trained state's layout changes; artifacts with another version are refused
    state_version: ClassVar[int] = 1
    #: config fields that choose how a method runs, not what it computes (the methods document
    #: identical results for any value: dask workers, a scheduler address, progress output).
    #: Every other field changed from ``Config()``'s default is a reduced or changed protocol
    #: (:func:`protocol_changes`). A method whose other fields are result-independent too
    #: extends this tuple.
    execution_keys: ClassVar[tuple[str, ...]] = ("workers", "scheduler", "verbose")

    def __init__(self, config: Any = None) -> None:
        self.config = config if config is not None else self.Config()
        self.trained_on: DatasetInfo | None = None

    @abstractmethod
    def fit(self, train: TrainingSet) -> None:
        """Train on ``train`` (sets whatever :meth:`state` returns)."""

    def train(self, train: TrainingSet) -> Baseline:
        """:meth:`fit`, then record the dataset trained on (what a saved artifact names)."""
        self.fit(train)
        self.trained_on = train.info
        return self

    @abstractmethod
    def predict(self, frame: Frame, *, camera: CameraParams, regions: np.ndarray | None = None) -> FramePrediction:
        """Predict one frame. ``regions`` is the ``(H, W)`` int region map (1..R, 0 = none) of
        :func:`nyud.regions.region_map` on the ground truth, for region tasks."""

    @abstractmethod
    def state(self) -> dict:
        """The trained model as picklable data."""

    @abstractmethod
    def set_state(self, state: dict) -> None:
        """Restore a model returned by :meth:`state`."""

    def config_dict(self) -> dict:
        return dataclasses.asdict(self.config)


#: the prefix of ``config.protocol`` in a submission manifest and a result record that marks a
#: reduced or changed protocol (the same key the table drivers write, docs/leaderboard.md)
REDUCED_PREFIX = "reduced/changed: "


def protocol_changes(cls: type, config: Any) -> list[str]:
    """What ``config`` changes from the method's protocol: ``["work_scale=0.25 (protocol 1.0)"]``.

    The protocol is ``cls.Config()``, the registered defaults. Fields in ``cls.execution_keys``
    (``workers``, ``scheduler``, ``verbose``: result-independent) are not changes.
    """
    defaults = cls.Config()
    return [f"{name}={_short(value)!r} (protocol {_short(getattr(defaults, name))!r})"
            for name, value in changed_fields(cls, config).items()]


def changed_fields(cls: type, config: Any) -> dict[str, Any]:
    """The fields of ``config`` that differ from the protocol's ``cls.Config()``, in field order,
    leaving out ``cls.execution_keys`` (result-independent): ``{"work_scale": 0.25}``."""
    defaults = cls.Config()
    skip = set(getattr(cls, "execution_keys", ()))
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config)
            if f.name not in skip and hasattr(defaults, f.name)
            and getattr(config, f.name) != getattr(defaults, f.name)}


def _short(value: Any) -> Any:
    """A local absolute path as ``…/<last part>`` (the note is published on the page; the
    config itself keeps the whole value)."""
    if isinstance(value, str) and value.startswith(("/", "~/")):
        return "…/" + value.rstrip("/").rsplit("/", 1)[-1]
    return value


def protocol_note(model: Baseline) -> str | None:
    """``"reduced/changed: ..."`` for a model trained or run off its protocol, else ``None``.

    One mechanism for every departure from the protocol: the config changes
    (:func:`protocol_changes`, e.g. ``nyud baseline fit --set work_scale=0.25`` or ``nyud
    reproduce --set``) and the frame cuts of ``nyud baseline fit/predict --frames N`` (kept in
    ``model.protocol_cuts``, saved in the artifact). The submission's manifest carries it as
    ``config.protocol``, ``nyud score`` copies it into the result, and the tables and page show
    such results as a reduced/changed protocol (:func:`nyud.leaderboard.tables.reduced_protocol`).
    """
    parts = protocol_changes(type(model), model.config) + list(getattr(model, "protocol_cuts", ()))
    return REDUCED_PREFIX + "; ".join(parts) if parts else None


def parse_config(config_type: type, overrides: dict[str, str] | Sequence[str] | None) -> Any:
    """Build a config dataclass from ``KEY=VALUE`` strings (or a dict), converting to field types.

    Unknown keys and values that do not convert raise :class:`~nyud.errors.UserError` naming the
    key and the accepted ones.
    """
    if overrides is None:
        return config_type()
    if not isinstance(overrides, dict):
        items = {}
        for text in overrides:
            key, sep, value = str(text).partition("=")
            if not sep:
                raise UserError("a config override is KEY=VALUE", field="--set", expected="KEY=VALUE", got=text)
            items[key.strip()] = value.strip()
        overrides = items
    fields = {f.name: f for f in dataclasses.fields(config_type)}
    defaults = config_type()
    values = {}
    for key, value in overrides.items():
        if key not in fields:
            raise UserError(f"unknown config key for {config_type.__name__}", field=key,
                            expected=f"one of {sorted(fields)}", got=key)
        kind = type(getattr(defaults, key))
        if not isinstance(value, str):
            values[key] = value
            continue
        try:
            if kind is bool:
                if value.lower() not in ("1", "0", "true", "false", "yes", "no"):
                    raise ValueError(value)
                values[key] = value.lower() in ("1", "true", "yes")
            elif kind in (int, float, str):
                values[key] = kind(value)
            elif getattr(defaults, key) is None:
                values[key] = None if value.lower() in ("none", "") else type(value)(value)
            else:
                values[key] = kind(value)
        except (TypeError, ValueError):
            raise UserError("config value has the wrong type", field=key, expected=kind.__name__,
                            got=value) from None
    return dataclasses.replace(defaults, **values)
