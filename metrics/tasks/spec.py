"""What a scoring task is: its submission payload, its accumulator, its result keys and columns.

A task (docs/submission-format.md, docs/metrics.md) is one subclass of :class:`Task` in one
module of :mod:`nyud.metrics.tasks`, exposing a module-level instance named ``TASK``. The
scorer (:mod:`nyud.metrics.scoring`), the baseline interface and submission writer
(:mod:`nyud.baselines.interface`, :mod:`nyud.baselines.submission`), the result schema
(:mod:`nyud.leaderboard.schema`), the CLI and the leaderboard page all read the registry
(:func:`nyud.metrics.tasks.get_task`); none keeps its own list of tasks.

A task declares

- its **payload** (:meth:`Task.layout`): the per-frame files (:class:`FrameFile`, e.g.
  ``<scene_id>/<stem>.png``) and the split-level JSON files (``support.json``) of a
  submission; the scorer indexes a submission's files against it (missing, extra, duplicate and
  unexpected files are problems), and hands each frame's files to :meth:`Task.score_frame`
  through a :class:`FrameInput`, which reads and validates them;
- its **accumulator** (:meth:`Task.accumulator`; ``merge`` must be exact, see docs/metrics.md);
- its **result keys** (aggregate metric keys, count keys, fraction keys for the schema), its
  **headline metric** and the direction in which it is better, and its **leaderboard columns**;
- the manifest keys it reads (:meth:`Task.context`), and which result fields must agree before
  two results may be ranked together (:attr:`Task.comparable_fields`);
- the leaderboard plots of its page (:attr:`Task.plots`), and whether ``nyud score`` scores it
  at all (:attr:`Task.scored`; a driver-recorded task such as ``region-classes`` is not).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np


@dataclass(frozen=True)
class Column:
    """A leaderboard column: a metric key, its heading, and which way is better."""

    key: str
    label: str
    higher_is_better: bool = True


@dataclass(frozen=True)
class FrameFile:
    """One file per frame: ``<scene_id>/<depth stem><suffix>`` for one of ``suffixes``.

    ``key`` names it for :meth:`FrameInput.member`; several suffixes are alternatives (exactly
    one may be present, e.g. ``.tree.npz`` or ``.tree.json``).
    """

    key: str
    suffixes: tuple[str, ...]
    describe: str
    required: bool = True


@dataclass(frozen=True)
class Payload:
    """The files of a submission besides ``manifest.json``."""

    frame_files: tuple[FrameFile, ...] = ()
    json_files: tuple[str, ...] = ()

    def describe(self) -> str:
        parts = ["manifest.json"]
        parts += [f"<scene_id>/<depth stem>{' or '.join(f.suffixes)} per frame ({f.describe})"
                  for f in self.frame_files]
        parts += list(self.json_files)
        return ", ".join(parts)


class FrameProblem(Exception):
    """Problems with one frame's prediction (collected by the scorer, not shown as a traceback)."""

    def __init__(self, problems: list[str]):
        super().__init__("; ".join(problems))
        self.problems = problems


@dataclass
class FrameInput:
    """One frame's ground truth and submitted files, as :meth:`Task.score_frame` sees them.

    Attributes
    ----------
    frame_id
        The frame.
    annotation
        Its :class:`nyud.records.Annotation`.
    ground_truth
        The dataset version (for per-frame extras, e.g. extent or completion truth).
    members
        ``FrameFile.key -> submission member name`` of the files present for this frame.
    json_entries
        ``json file name -> this frame's entry`` (absent when the file has no entry for it).
    read
        ``read(member name) -> bytes`` (size-limited; raises ``SubmissionError``).
    """

    frame_id: str
    annotation: Any
    ground_truth: Any
    members: Mapping[str, str]
    json_entries: Mapping[str, Any]
    read: Callable[[str], bytes]

    def member(self, key: str) -> str:
        """The member name of this frame's ``key`` file, or a "missing prediction" problem."""
        from nyud.metrics.submission import problem

        name = self.members.get(key)
        if name is None:
            raise FrameProblem([problem(f"missing prediction (no {key} file for this frame)",
                                        where=self.frame_id)])
        return name

    def label_png(self, key: str = "png") -> np.ndarray:
        """This frame's 16-bit PNG, decoded and checked against the frame's size."""
        from nyud.metrics.submission import decode_label_png

        name = self.member(key)
        image, problems = decode_label_png(self.read(name), where=name, shape=self.annotation.shape)
        if problems:
            raise FrameProblem(problems)
        return image

    def json_entry(self, json_name: str) -> Any:
        from nyud.metrics.submission import problem

        if json_name not in self.json_entries:
            raise FrameProblem([problem("missing prediction", where=f"{json_name}: frame {self.frame_id}")])
        return self.json_entries[json_name]


@dataclass
class TaskOutput:
    """What :meth:`Task.finish` returns: aggregate metrics, integer counts, extra result fields."""

    metrics: dict
    counts: dict = field(default_factory=dict)
    fields: dict = field(default_factory=dict)


class Task:
    """Base class of a scoring task (see the module docstring)."""

    #: registry key, the manifest's ``task``
    name: ClassVar[str] = ""
    #: one line for ``--help`` and docs
    summary: ClassVar[str] = ""
    #: position in listings (tables, the page, ``--task`` choices)
    order: ClassVar[int] = 100
    #: the metric a leaderboard ranks by, and whether higher is better
    headline: ClassVar[str] = ""
    higher_is_better: ClassVar[bool] = True
    #: aggregate metric keys the task may write under ``metrics``
    result_keys: ClassVar[tuple[str, ...]] = ()
    #: integer totals written under ``counts`` (not ranked)
    count_keys: ClassVar[tuple[str, ...]] = ()
    #: metric keys whose value is a fraction in [0, 1] (checked by the result schema)
    fraction_keys: ClassVar[frozenset[str]] = frozenset()
    #: metric keys holding a dict ``str(x) -> number`` (curves)
    curve_keys: ClassVar[frozenset[str]] = frozenset()
    #: metric keys holding per-class lists
    list_keys: ClassVar[frozenset[str]] = frozenset()
    #: leaderboard columns, headline first
    columns: ClassVar[tuple[Column, ...]] = ()
    #: result fields that must be equal for two results to be ranked together (besides dataset,
    #: version, split and split set)
    comparable_fields: ClassVar[tuple[str, ...]] = ()
    #: baselines predict this task on the ground-truth regions (:func:`nyud.regions.region_map`)
    region_task: ClassVar[bool] = False
    #: manifest keys besides the common ones that this task reads, with their meaning
    manifest_keys: ClassVar[Mapping[str, str]] = {}
    #: False: results are recorded by a driver (:mod:`nyud.leaderboard.records`, provenance
    #: "reported"); ``nyud score`` refuses a submission of this task
    scored: ClassVar[bool] = True
    #: leaderboard plots shown on this task's page (names or name prefixes of
    #: :mod:`nyud.leaderboard.plots`; ``<task>-summary`` draws :attr:`columns`)
    plots: ClassVar[tuple[str, ...]] = ()

    # ------------------------------------------------------------------ scoring
    def context(self, manifest: dict, ground_truth: Any, names: tuple[str, ...], options: Any,
                problems: list[str]) -> Any:
        """Per-submission settings from the manifest (problems are appended, not raised)."""
        return None

    def layout(self, ctx: Any) -> Payload:
        raise NotImplementedError

    def accumulator(self, ctx: Any, options: Any):
        raise NotImplementedError

    def score_frame(self, ctx: Any, options: Any, acc: Any, frame: FrameInput) -> dict:
        """Read, validate and score one frame into ``acc``; return its per-image metrics."""
        raise NotImplementedError

    def finish(self, ctx: Any, options: Any, acc: Any) -> TaskOutput:
        raise NotImplementedError

    # ------------------------------------------------------------------ writing (baselines)
    def encode(self, predictions: Mapping[str, Any], *, manifest: dict) -> dict[str, bytes]:
        """A submission's payload files ``{relative path: bytes}`` from baseline predictions
        (:class:`nyud.baselines.interface.FramePrediction`); ``manifest`` may be extended."""
        raise NotImplementedError(f"task {self.name!r} has no submission writer")

    def __repr__(self) -> str:
        return f"<task {self.name}>"

    def __reduce__(self):  # pickled by name: dask workers look the task up in their registry
        from nyud.metrics.tasks import get_task

        return (get_task, (self.name,))
