"""Visual results per method: the one interface through which every method family draws.

A *drawer* turns one method's prediction on one test frame into a matplotlib figure with a
legend. The page shows, on each method's page, the drawings of a few fixed test frames (the
first :data:`EXAMPLES` annotated frames of the result's test split, in frame-id order, so every
method of a dataset version is drawn on the same frames).

Adding a drawing for a method family (semantic, segmentation, instance, extent, ...)
-----------------------------------------------------------------------------------
Put a module in ``leaderboard/drawers/`` (package ``nyud.leaderboard.drawers``; every module
there is imported when drawings are made) that registers its drawers::

    from nyud.leaderboard.drawings import Drawer, FrameView, register

    def draw_labels(view: FrameView):            # -> matplotlib.figure.Figure with a legend
        predicted = view.prediction_png()        # (H, W) uint16 from the submission, or None
        ...

    register(Drawer(name="semantic-labels", tasks=("semantic",), draw=draw_labels,
                    caption="Predicted labels beside the truth; errors in red."))

Third-party packages register the same way from a module named in the ``nyud.drawings``
entry-point group. A drawer

- reads only what :class:`FrameView` gives it (the stored result, the frame, its ground-truth
  annotation, the dataset version for extra ground truth, and the method's submission files);
- raises :class:`NoDrawing` with the reason when it cannot draw this frame (the reason is shown
  among the skipped drawings; nothing is ever replaced by a picture of something else);
- must give its figure a legend (``ax.legend`` or ``figure.legend``): a figure without one is
  refused, since colours that are not explained are not a result.

The submission is found from the result's ``submission.path`` (written by ``nyud score``) or,
when that is gone or was relative to another folder, under ``submissions_root/<its last part>``
(``submissions_root/<method>`` for a result without a recorded path).
"""

from __future__ import annotations

import importlib
import io
import pkgutil
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import numpy as np

from nyud.io import atomic_write_bytes

#: how many fixed test frames each method is drawn on
EXAMPLES = 2
ENTRY_POINT_GROUP = "nyud.drawings"


class NoDrawing(Exception):
    """A drawer cannot draw this frame; the message says why."""


@dataclass
class FrameView:
    """Everything a drawer may read for one result on one frame.

    Attributes
    ----------
    result
        The stored result (:class:`nyud.leaderboard.store.StoredResult`): method, task, config,
        ``extra`` (e.g. ``regions``, ``options``), metrics.
    frame_id
        The test frame drawn.
    dataset
        The opened dataset version (``read_frame``, ``read_annotation``, ``read_extent``, ...).
    submission
        The opened submission (:func:`nyud.metrics.submission.open_submission`) or ``None``.
    per_image
        This frame's per-image metrics of the result (may be empty).
    """

    result: Any
    frame_id: str
    dataset: Any
    submission: Any = None
    per_image: dict = field(default_factory=dict)

    @cached_property
    def frame(self):
        return self.dataset.read_frame(self.frame_id)

    @cached_property
    def annotation(self):
        return self.dataset.read_annotation(self.frame_id)

    def required_annotation(self):
        """The frame's annotation, or :class:`NoDrawing` when it has none."""
        if self.annotation is None:
            raise NoDrawing(f"{self.frame_id} has no annotation")
        return self.annotation

    def score_options(self):
        """The :class:`nyud.metrics.options.ScoreOptions` the result was scored with (recorded in
        its ``extra``), so a drawing judges as the scorer did; :class:`NoDrawing` when they cannot
        be rebuilt (e.g. a custom structure mapping, which a result does not record)."""
        from nyud.errors import UserError
        from nyud.metrics.options import ScoreOptions

        try:
            return ScoreOptions.from_dict(self.result.extra.get("options") or {})
        except UserError as why:
            raise NoDrawing(f"its scoring options cannot be reproduced: {why}") from None

    @property
    def rgb(self) -> np.ndarray:
        return self.frame.rgb

    @property
    def regions_source(self) -> str:
        from nyud.leaderboard.tables import region_source

        return region_source(self.result)

    def _need_submission(self):
        if self.submission is None:
            raise NoDrawing(f"the submission of {self.result.method} is not available here")
        return self.submission

    def prediction_png(self) -> np.ndarray:
        """The submission's ``<frame id>.png`` (labels, instances, extent or segments)."""
        from nyud.metrics.submission import decode_label_png

        sub = self._need_submission()
        name = next((n for n in sub.files if n.lower() == f"{self.frame_id}.png".lower()), None)
        if name is None:
            raise NoDrawing(f"the submission has no {self.frame_id}.png")
        image, problems = decode_label_png(sub.read(name), where=name, shape=self.frame.rgb.shape[:2])
        if image is None:
            raise NoDrawing(f"{name}: {'; '.join(problems)}")
        return image

    def prediction_json(self, member: str) -> Any:
        """This frame's entry of the submission's JSON member (``support.json``, ``structure.json``)."""
        from nyud.metrics.submission import strict_json_loads

        sub = self._need_submission()
        if member not in sub.files:
            raise NoDrawing(f"the submission has no {member}")
        payload = strict_json_loads(sub.read(member))
        if not isinstance(payload, dict) or self.frame_id not in payload:
            raise NoDrawing(f"{member} has no entry for {self.frame_id}")
        return payload[self.frame_id]


@dataclass(frozen=True)
class Drawer:
    """One kind of drawing.

    Attributes
    ----------
    name
        File-name stem and identity, e.g. ``support-arrows``.
    tasks
        Tasks whose results it draws.
    draw
        ``draw(view: FrameView) -> matplotlib.figure.Figure`` (with a legend).
    caption
        What the drawing shows and what its colours mean (under the picture on the page).
    applies
        ``applies(result) -> bool``: further restriction (e.g. only segmentation regions).
    """

    name: str
    tasks: tuple[str, ...]
    draw: Callable[[FrameView], Any]
    caption: str = ""
    applies: Callable[[Any], bool] = field(default=lambda result: True)


_REGISTRY: dict[str, Drawer] = {}
_LOADED = False


def register(drawer: Drawer) -> Drawer:
    """Add (or replace, by name) a drawer."""
    if not re.fullmatch(r"[a-z0-9][a-z0-9._-]*", drawer.name):
        raise ValueError(f"drawer name must be lower-case letters, digits, '.', '_', '-': {drawer.name!r}")
    _REGISTRY[drawer.name] = drawer
    return drawer


def _load_builtin() -> None:
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    package = importlib.import_module("nyud.leaderboard.drawers")
    for module in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        importlib.import_module(f"{package.__name__}.{module.name}")
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        loaded = entry.load()  # a module (registers on import) or a Drawer object
        if isinstance(loaded, Drawer):
            register(loaded)


def drawers(task: str | None = None) -> list[Drawer]:
    """Every registered drawer (of one task), by name."""
    _load_builtin()
    return [d for _, d in sorted(_REGISTRY.items()) if task is None or task in d.tasks]


def has_legend(figure) -> bool:
    return bool(figure.legends) or any(ax.get_legend() is not None for ax in figure.axes)


def example_frames(dataset, result, count: int = EXAMPLES) -> list[str]:
    """The fixed frames a result is drawn on: the first ``count`` annotated frames (by id) of its
    test split."""
    ids = sorted(dataset.splits.get(result.split_set, {}).get(result.split, []))
    chosen = []
    for frame_id in ids:
        if dataset.read_annotation(frame_id) is not None:
            chosen.append(frame_id)
        if len(chosen) == count:
            break
    return chosen


def _submission(result, submissions_root: Path | None):
    from nyud.errors import NyudError
    from nyud.metrics.submission import open_submission

    candidates = []
    recorded = (result.extra.get("submission") or {}).get("path")
    names = [result.method, f"{result.method}.zip"]
    if recorded:
        candidates.append(Path(recorded))
        # by the recorded name only: `<method>.segmentation` or `<method>.set-XXXXXX` (nyud
        # reproduce) must not fall back to the method's own (ground-truth, protocol) submission
        names = [Path(recorded).name]
    if submissions_root is not None:
        candidates += [Path(submissions_root) / name for name in names]
    for path in candidates:
        if path.exists():
            try:
                return open_submission(path)
            except (NyudError, OSError):
                continue
    return None


def _drawn_results(results: Sequence) -> list:
    """One result per method, task and region source: the latest on split set ``default`` if there
    is one, else the latest of the first split set by name; among the full-protocol results when
    there are any (as the tables: a reduced/changed one, e.g. ``nyud reproduce --set``, beside
    them is not the method's picture)."""
    from nyud.leaderboard.tables import reduced_protocol, region_source

    groups: dict[tuple, list] = {}
    for r in results:
        groups.setdefault((r.method, r.task, region_source(r)), []).append(r)
    chosen = []
    for _key, members in sorted(groups.items()):
        members = [r for r in members if reduced_protocol(r) is None] or members
        default = [r for r in members if r.split_set == "default"]
        pool = default or [r for r in members if r.split_set == min(m.split_set for m in members)]
        chosen.append(pool[-1])
    return chosen


def _save_png(figure) -> bytes:
    buffer = io.BytesIO()
    # zlib level 2: a fifth of the default level's (6) encoding time for ~20 % larger files
    figure.savefig(buffer, format="png", dpi=90, metadata={"Software": None}, pil_kwargs={"compress_level": 2})
    return buffer.getvalue()


def _title(figure) -> str:
    suptitle = getattr(figure, "_suptitle", None)
    if suptitle is not None and suptitle.get_text():
        return suptitle.get_text()
    return figure.axes[0].get_title() if figure.axes else ""


def safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text.replace("/", "__"))


@dataclass(frozen=True)
class _DrawingJob:
    """One drawer on one frame of one result (everything a worker process needs to draw it)."""

    result: Any
    drawer: str
    frame_id: str
    path: Path
    name: str
    regions: str
    per_image: dict
    datasets_root: str
    submissions_root: str | None


#: per process: the opened dataset versions and submissions (a forked worker opens its own)
_OPENED: dict[tuple, Any] = {}


def _opened(key: tuple, opener: Callable[[], Any]) -> Any:
    import os

    key = (os.getpid(), *key)
    if key not in _OPENED:
        _OPENED[key] = opener()
    return _OPENED[key]


def _close_opened() -> None:
    import os

    for key in [k for k in _OPENED if k[0] == os.getpid()]:
        handle = _OPENED.pop(key)
        if handle is not None and hasattr(handle, "close"):
            handle.close()


#: per process, during one :func:`write_drawings`: what was read of the example frames. Every
#: drawer of every method draws the same few frames, so each frame is read (HDF5, hash check,
#: decode) once, not once per drawing; the planning's reads (the parent's) are inherited by the
#: forked workers. The arrays are read-only, so no drawing can change what the next one sees.
_READS: dict[tuple, Any] = {}


def _read_only(value):
    if isinstance(value, np.ndarray):
        value.setflags(write=False)
    elif isinstance(value, dict):
        for item in value.values():
            _read_only(item)
    elif hasattr(value, "__dict__"):
        for item in vars(value).values():
            if isinstance(item, np.ndarray):
                item.setflags(write=False)
    return value


class _KeptReads:
    """A dataset version whose per-frame reads are kept in :data:`_READS` (see there)."""

    def __init__(self, dataset, key: tuple):
        self._dataset = dataset
        self._key = key

    def __getattr__(self, name):
        return getattr(self._dataset, name)

    def __enter__(self):
        self._dataset.__enter__()
        return self

    def __exit__(self, *exc):
        return self._dataset.__exit__(*exc)

    def _kept(self, method: str, frame_id: str):
        key = (*self._key, method, frame_id)
        if key not in _READS:
            _READS[key] = _read_only(getattr(self._dataset, method)(frame_id))
        return _READS[key]

    def read_frame(self, frame_id: str):
        return self._kept("read_frame", frame_id)

    def read_annotation(self, frame_id: str):
        return self._kept("read_annotation", frame_id)

    def read_extras(self, frame_id: str) -> dict:
        return dict(self._kept("read_extras", frame_id))

    def read_extent(self, frame_id: str):
        return self._kept("read_extent", frame_id)


def _open_version(root: str, name: str, version: str) -> _KeptReads:
    from nyud.store import DatasetStore

    return _KeptReads(DatasetStore(root).open(name, version), (root, name, version))


# the reason of a drawing not drawn because its drawer broke (a bug), not for want of data
FAILED = "FAILED: "


def is_failure(reason: str) -> bool:
    """Whether a skipped plot's reason is a drawer failure (a bug to fix, not missing data)."""
    return reason.startswith(FAILED)


def _render(job: _DrawingJob) -> tuple[Any, tuple[str, str] | None]:
    """Draw and write one drawing: ``(Plot, None)``, or ``(None, (name, reason))`` when not drawn."""
    from nyud.leaderboard.plots import Plot

    result = job.result
    dataset = _opened(("dataset", job.datasets_root, result.dataset_name, result.dataset_version),
                      lambda: _open_version(job.datasets_root, result.dataset_name, result.dataset_version))
    submission = _opened(("submission", result.method, str((result.extra.get("submission") or {}).get("path")),
                          job.submissions_root),
                         lambda: _submission(result, Path(job.submissions_root) if job.submissions_root else None))
    drawer = _REGISTRY[job.drawer]
    view = FrameView(result, job.frame_id, dataset, submission, job.per_image)
    try:
        figure = drawer.draw(view)
    except NoDrawing as why:
        return None, (f"{job.name} {job.frame_id}", str(why))
    except Exception as exc:  # noqa: BLE001 - a broken drawer never breaks the page
        return None, (f"{job.name} {job.frame_id}", f"{FAILED}drawer {drawer.name} raised {type(exc).__name__}: {exc}")
    if not has_legend(figure):
        return None, (f"{job.name} {job.frame_id}", f"drawer {drawer.name} made a figure without a legend")
    atomic_write_bytes(job.path, _save_png(figure))
    title = _title(figure) or drawer.name
    caption = (f"{drawer.caption} Method {result.method} ({job.regions.replace('_', ' ')} regions), "
               f"test frame {job.frame_id}, dataset {result.dataset}.")
    return Plot(f"{result.dataset}/{job.name}/{job.frame_id}", title or drawer.name, caption, [job.path],
                method=result.method), None


def _map_in_processes(fn: Callable, items: Sequence, workers: int) -> list:
    """``[fn(item) for item in items]``, in ``workers`` forked processes when there are several.

    Each item is drawn and written on its own (its file depends on nothing else), and the
    results come back in item order, so the page is the same whatever ``workers`` is. Where
    ``fork`` is not available the items run here, one by one.
    """
    import multiprocessing as mp

    if workers <= 1 or len(items) < 2 or "fork" not in mp.get_all_start_methods():
        return [fn(item) for item in items]
    with mp.get_context("fork").Pool(min(workers, len(items))) as pool:
        return pool.map(fn, items, chunksize=1)


def plan_drawings(results: Sequence, folder: Path, *, datasets_root=None, submissions_root=None,
                  per_image_of=None) -> list:
    """Which drawer is drawn on which frame of which result, in the order the page lists them.

    Returns a list of items, each a job (for :func:`render_drawing`) or a ``(name, reason)`` pair
    for what will not be drawn. The frames read while planning are kept (see :data:`_READS`) for
    the drawing, here or in forked workers, until :func:`release_drawings`.
    """
    from nyud.leaderboard.tables import region_source

    results = list(results)
    if not results:
        return []
    try:
        from nyud.cli.common import default_store_root

        first = results[0]
        root = str(datasets_root or default_store_root())
        dataset = _open_version(root, first.dataset_name, first.dataset_version)
    except Exception as exc:  # noqa: BLE001 - any failure only means "no drawings"
        return [("drawings", f"dataset {results[0].dataset} not readable, so nothing is drawn: {exc}")]
    order: list = []
    with dataset:
        for result in _drawn_results(results):
            applicable = [d for d in drawers(result.task) if d.applies(result)]
            if not applicable:
                continue
            regions = region_source(result)
            tag = result.method + ("" if regions == "ground_truth" else f"-{regions}")
            frames = example_frames(dataset, result)
            if not frames:
                order.append((f"drawings/{tag}", "no annotated frame in its test split"))
                continue
            per_image = per_image_of(result.id) if per_image_of else {}
            for drawer in applicable:
                for frame_id in frames:
                    path = folder / "drawings" / safe_name(tag) / f"{drawer.name}-{safe_name(frame_id)}.png"
                    order.append(_DrawingJob(result, drawer.name, frame_id, path, f"drawings/{tag}/{drawer.name}",
                                             regions, per_image.get(frame_id, {}), root,
                                             str(submissions_root) if submissions_root else None))
    return order


def is_drawing_job(item) -> bool:
    return isinstance(item, _DrawingJob)


#: one drawing job, drawn and written: ``(Plot, None)`` or ``(None, (name, reason))``
render_drawing = _render


def release_drawings() -> None:
    """Close what the drawings opened in this process and forget the kept frame reads."""
    _close_opened()
    _READS.clear()


def collect_drawings(order: Sequence, rendered: Sequence) -> tuple[list, list]:
    """``(plots, skipped)`` of a :func:`plan_drawings` plan, given :func:`render_drawing`'s
    outcomes of its jobs (in plan order)."""
    done = iter(rendered)
    plots: list = []
    skipped: list[tuple[str, str]] = []
    for item in order:
        if not isinstance(item, _DrawingJob):
            skipped.append(item)
            continue
        plot, why = next(done)
        if plot is not None:
            plots.append(plot)
        else:
            skipped.append(why)
    return plots, skipped


def write_drawings(results: Sequence, folder: Path, *, datasets_root=None, submissions_root=None,
                   per_image_of=None, workers: int = 1):
    """Draw every applicable drawer for every method's result on its fixed test frames.

    Returns ``(plots, skipped)``: :class:`nyud.leaderboard.plots.Plot` objects (``method`` set)
    and ``(name, reason)`` pairs for what was not drawn. ``workers > 1`` draws in that many
    forked processes (same files, same order). (:func:`nyud.leaderboard.plots.write_plots`
    draws the same plan in one pool with the plots.)
    """
    order = plan_drawings(results, folder, datasets_root=datasets_root, submissions_root=submissions_root,
                          per_image_of=per_image_of)
    jobs = [item for item in order if isinstance(item, _DrawingJob)]
    try:
        rendered = _map_in_processes(_render, jobs, workers)
    finally:
        release_drawings()
    return collect_drawings(order, rendered)


# -- kept for callers of the earlier module: ground-truth support drawings --------------------
def support_drawings(results: Sequence, folder: Path, *, datasets_root=None):
    """The method drawings of the support results only (see :func:`write_drawings`)."""
    return write_drawings([r for r in results if r.task == "support"], folder, datasets_root=datasets_root)
