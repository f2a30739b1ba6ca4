"""``nyud build``: extracted frames + annotations + splits -> a new dataset version in the store.

Inputs are the frames folder of ``nyud extract`` / ``nyud fill``
(:mod:`nyud.capture.frames`) and an annotation folder of ``nyud labelme import``
(:mod:`nyud.annotations.io`; support relations travel inside the annotations). By default the
version holds the frames that have annotations: the labelled set, as NYU's labelled files do
(thesis section 3.2.3: a few frames per room selected and densely labelled; 3.2.5 semantic and
instance labels; 3.2.6 support labels). ``all_frames=True`` adds the unlabelled ones.

Semantic-version rules, checked against the parent version (the ``--parent``, else the
latest version of the dataset, if any):

=========  ===================================================================================
bump       when
=========  ===================================================================================
major      the schema changed: the store format, the kinds of arrays stored per frame (e.g.
           ``filled_depth`` dropped), or the meaning of existing label ids (vocabulary names
           removed or reordered); also frames removed (users' references break)
minor      new frames or new annotations (incl. names appended to the vocabulary), or new
           extra ground truth of existing frames (``--extents``: support-extent masks)
patch      corrected labels, support relations, images or depth of existing frames, corrected
           extra ground truth, or changed splits / camera parameters
=========  ===================================================================================

Extra ground truth (``extra:<name>`` arrays, e.g. ``extra:extent``) is optional per frame, so it
is not part of the schema: adding it to frames is a minor change, changing it a patch, removing
it from a frame that had it a major one (scoring that relies on it breaks).

The version must be exactly the next one for the largest change found (``1.2.3`` + minor =
``1.3.0``); a wrong bump is refused naming the expected version, and a build that changes
nothing is refused. The CHANGELOG is the store's diff (:func:`nyud.store.diff`) of the parent
and the new version, computed before the version becomes visible, so a refused build leaves
nothing behind.

Builds are reproducible: frames are added in frame-id order, splits depend only on the seed
and the frame ids, and the content hash (:mod:`nyud.store.hashing`) covers only content, so the
same inputs and configuration give the same content hash.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from nyud.camera import CameraParams
from nyud.errors import DatasetError, InputFormatError
from nyud.records import Annotation, Frame
from nyud.splits import SplitConfig, load_config, make_splits, summarise
from nyud.store import DatasetStore, DiffReport, diff, parse_version
from nyud.store.encoding import EXTRA_PREFIX
from nyud.store.store import check_dataset_name
from nyud.store.version import FORMAT

BUMPS = ("major", "minor", "patch")


# -- version rules (pure) ---------------------------------------------------------------------

def schema_of(frames: dict, names: tuple[str, ...], fmt: str = FORMAT) -> dict:
    """What a version's *schema* is: store format and the array kinds its frames carry.

    Optional extra ground truth (``extra:*`` arrays) is not schema; :meth:`DiffReport.kind` rates it.
    """
    kinds = sorted({k for entry in frames.values() for k in entry["arrays"]
                    if not k.startswith(EXTRA_PREFIX)})
    return {"format": fmt, "arrays": kinds}


def required_bump(report: DiffReport, *, parent_schema: dict, schema: dict) -> str:
    """The semantic-version part a change calls for: ``major``, ``minor``, ``patch`` or ``none``.

    A change of the storage schema is major; everything else is :meth:`DiffReport.kind`'s rule
    (which also rates extra ground truth: removed from a frame, major; added, minor; corrected,
    patch).
    """
    if parent_schema != schema:
        return "major"
    return report.kind()


def expected_version(parent: str, bump: str) -> str:
    """``expected_version("1.2.3", "minor") == "1.3.0"``."""
    return str(parse_version(parent).bump(bump))


def check_version(parent: str, version: str, bump: str, reasons: list[str] | None = None) -> None:
    """Refuse ``version`` unless it is the next version of ``parent`` for a ``bump`` change.

    ``reasons`` (:meth:`DiffReport.reasons`) name what changed, e.g. "split sets changed
    (default/train, default/test)" or "3 frame(s) removed (a, b, c)"; a refusal lists them.

    Raises
    ------
    DatasetError
        Naming the change found, what changed and the version expected.
    """
    if bump == "none":
        raise DatasetError(f"nothing changed from {parent}; no new version is needed",
                           field="version", expected=f"changes since {parent}",
                           got=f"{version} with identical content")
    wanted = expected_version(parent, bump)
    if version != wanted:
        what = f" ({'; '.join(reasons)})" if reasons else ""
        raise DatasetError(f"wrong version bump: the changes since {parent} are a {bump} "
                           f"change{what}", field="version", expected=wanted, got=version)


def plausible_successor(parent: str, version: str) -> None:
    """Cheap check before any work: ``version`` must be one of the three possible bumps."""
    options = [expected_version(parent, b) for b in BUMPS]
    if version not in options:
        raise DatasetError(f"version must follow its parent {parent}", field="version",
                           expected=" | ".join(f"{v} ({b})" for v, b in zip(options, BUMPS)),
                           got=version)


# -- inputs -----------------------------------------------------------------------------------

@dataclass
class BuildInputs:
    """What a build reads, checked before anything is written."""

    frames_dir: Path
    annotations_dir: Path
    frame_ids: list[str]
    names: tuple[str, ...]
    annotated: set[str]
    scene_of: dict[str, str]
    sidecars: dict[str, dict]
    camera: CameraParams
    unannotated: list[str] = field(default_factory=list)


def frame_classes(inputs: BuildInputs, class_set: str) -> dict[str, set[int]]:
    """Frame id -> the classes of ``class_set`` (nyud.metrics.classsets) its labels show, for
    splits that cover the classes (reads every frame's annotation once)."""
    from nyud.annotations import io as ann_io
    from nyud.metrics.classsets import resolve_class_set

    lut = resolve_class_set(class_set, inputs.names).lut
    out = {}
    for frame_id in inputs.frame_ids:
        if frame_id in inputs.annotated:
            labels = ann_io.read_annotation(inputs.annotations_dir, frame_id, inputs.names).labels
            out[frame_id] = {int(c) for c in np.unique(lut[np.unique(labels)])} - {0}
    return out


def dataset_frame_classes(ds, class_set: str) -> dict[str, set[int]]:
    """:func:`frame_classes` of a stored dataset version (``nyud split``, resplits)."""
    from nyud.metrics.classsets import resolve_class_set

    lut = resolve_class_set(class_set, ds.names).lut
    out = {}
    for fid in ds.frame_ids:
        annotation = ds.read_annotation(fid)
        if annotation is not None:
            out[fid] = {int(c) for c in np.unique(lut[np.unique(annotation.labels)])} - {0}
    return out


def gather_inputs(frames_dir: str | Path, annotations_dir: str | Path, *,
                  all_frames: bool = False) -> BuildInputs:
    """List frames and annotations and check they fit together (no pixels read yet)."""
    from nyud.annotations import io as ann_io
    from nyud.capture import frames as frames_io

    frames_dir, annotations_dir = Path(frames_dir), Path(annotations_dir)
    if not annotations_dir.is_dir():
        raise InputFormatError("annotation folder not found", path=annotations_dir)
    frame_ids = frames_io.list_frame_ids(frames_dir)
    names = ann_io.read_vocabulary(annotations_dir)
    annotated = set(ann_io.frame_ids(annotations_dir))
    have = set(frame_ids)
    orphans = sorted(annotated - have)
    if orphans:
        raise InputFormatError(f"{len(orphans)} annotation(s) have no extracted frame (wrong "
                               "frames folder, or frames not extracted yet)",
                               path=annotations_dir, frame=orphans[0],
                               expected=f"a frame in {frames_dir}", got="no such frame")
    chosen = sorted(have) if all_frames else sorted(annotated)
    if not chosen:
        raise InputFormatError("nothing to build: no annotated frames", path=annotations_dir,
                               expected="at least one annotation", got=0)
    sidecars = {fid: frames_io.read_frame_meta(frames_dir, fid) for fid in chosen}
    scene_of = {fid: sidecars[fid].get("scene_id") or fid.partition("/")[0] for fid in chosen}
    camera_file = frames_dir / frames_io.CAMERA_FILE
    camera = frames_io.read_camera(frames_dir) if camera_file.is_file() else CameraParams.nyu_v2()
    return BuildInputs(frames_dir, annotations_dir, chosen, names, annotated & set(chosen),
                       scene_of, sidecars, camera,
                       unannotated=sorted(have - annotated) if not all_frames else [])


def raw_filenames(sidecars: dict[str, dict]) -> dict[str, dict[str, str]]:
    """Raw dump file names per frame (``<scene>/r-...ppm``) from the extract sidecars.

    Kept as provenance in the build config so that the nyu-mat export can fill
    ``rawRgbFilenames`` / ``rawDepthFilenames`` as the official file does.
    """
    out: dict[str, dict[str, str]] = {"rawRgbFilenames": {}, "rawDepthFilenames": {}}
    for fid, meta in sidecars.items():
        sources = meta.get("sources") or {}
        scene = meta.get("scene_id") or fid.partition("/")[0]
        for kind, key in (("rgb", "rawRgbFilenames"), ("depth", "rawDepthFilenames")):
            entry = sources.get(kind)
            name = entry[0] if isinstance(entry, list | tuple) and entry else entry
            if isinstance(name, str) and name:
                full = f"{scene}/{Path(name).name}"
                if key == "rawDepthFilenames" and full == f"{fid}.pgm":
                    continue  # the default the exporter derives from the frame id
                out[key][fid] = full
    return {k: v for k, v in out.items() if v}


def iter_inputs(inputs: BuildInputs) -> Iterator[tuple[Frame, Annotation | None]]:
    """Frames with their annotations, one at a time, in frame-id order."""
    from nyud.annotations import io as ann_io
    from nyud.capture import frames as frames_io

    for fid in inputs.frame_ids:
        # verified against the sidecar's hash: bit-rot in FRAMES must not enter a version that
        # then passes `nyud verify`
        frame = frames_io.read_extracted_frame(inputs.frames_dir, fid, verify=True)
        annotation = (ann_io.read_annotation(inputs.annotations_dir, fid, inputs.names)
                      if fid in inputs.annotated else None)
        yield frame, annotation


# -- extra ground truth: support-extent masks ----------------------------------------------------

#: npz key of an extent file (``nyud.synth.extent.write_extents`` writes them)
EXTENT_KEY = "extent"


def extent_files(extents_dir: str | Path, frame_ids: list[str], *,
                 label: str = "extent") -> tuple[dict[str, Path], list[str]]:
    """Extent files ``DIR/<scene_id>/<depth stem>.npz`` of the build's frames, and the frame ids
    of the files in ``DIR`` that belong to no frame of the build (left out, with a note).

    Raises
    ------
    InputFormatError
        ``DIR`` is not a folder, or none of its files belongs to a frame of the build.
    """
    extents_dir = Path(extents_dir)
    if not extents_dir.is_dir():
        raise InputFormatError(f"{label}s folder not found", path=extents_dir,
                               expected="a folder of <scene_id>/<depth stem>.npz files")
    found = {f"{p.parent.name}/{p.stem}": p for p in sorted(extents_dir.glob("*/*.npz"))}
    chosen = set(frame_ids)
    matched = {fid: found[fid] for fid in frame_ids if fid in found}
    if not matched:
        raise InputFormatError(f"no {label} file belongs to a frame of the build", path=extents_dir,
                               expected=f"e.g. {extents_dir / (frame_ids[0] + '.npz')}",
                               got=f"{len(found)} .npz file(s) of other frames" if found else "no .npz files")
    return matched, sorted(f for f in found if f not in chosen)


def read_extent_file(path: str | Path, frame_id: str,
                     shape: tuple[int, int] | None = None) -> np.ndarray:
    """The bool ``(H, W)`` extent mask of one frame from its npz file (key ``extent``).

    Raises
    ------
    InputFormatError
        Unreadable file, missing key, wrong dtype (not bool), not 2-D, or (with ``shape``) a
        size other than the frame's — naming the file and frame.
    """
    return read_extra_file(path, frame_id, (EXTENT_KEY,), shape, ndim=2, label="extent")[EXTENT_KEY]


#: npz keys of a scene-completion file (``nyud.synth.completion.write_completion`` writes them)
COMPLETION_KEYS = ("completion_occupied", "completion_evaluated")


def read_completion_file(path: str | Path, frame_id: str) -> dict[str, np.ndarray]:
    """The bool completion-grid truth of one frame (keys :data:`COMPLETION_KEYS`)."""
    from nyud.metrics.completion import GRID_SHAPE

    return read_extra_file(path, frame_id, COMPLETION_KEYS, GRID_SHAPE, ndim=3, label="completion")


def read_extra_file(path: str | Path, frame_id: str, keys: tuple[str, ...], shape, *,
                    ndim: int, label: str) -> dict[str, np.ndarray]:
    """Boolean arrays ``keys`` of an extra-ground-truth npz, each ``ndim``-D (and ``shape``).

    Raises
    ------
    InputFormatError
        Unreadable file, missing key, wrong dtype (not bool), wrong number of dimensions, or
        (with ``shape``) another size — naming the file, frame and key.
    """
    import zipfile

    path = Path(path)
    out = {}
    try:
        with np.load(path, allow_pickle=False) as data:
            for key in keys:
                if key not in data.files:
                    raise InputFormatError("extra ground-truth file lacks its array", path=path,
                                           frame=frame_id, field=key, expected=f"key '{key}'",
                                           got=sorted(data.files))
                out[key] = data[key]
    except InputFormatError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise InputFormatError(f"unreadable {label} file: {exc}", path=path,
                               frame=frame_id) from None
    for key, mask in out.items():
        if mask.dtype != np.bool_:
            raise InputFormatError("extra ground truth is boolean", path=path, frame=frame_id,
                                   field=key, expected="bool", got=str(mask.dtype))
        if mask.ndim != ndim or (shape is not None and mask.shape != tuple(shape)):
            raise InputFormatError("extra ground-truth size differs from the frame's", path=path,
                                   frame=frame_id, field=key,
                                   expected=tuple(shape) if shape is not None else f"{ndim}-D",
                                   got=mask.shape)
    return out


# -- the pending version, for diffing before it exists ----------------------------------------

class _PendingVersion:
    """The version being written, seen through the attributes :func:`nyud.store.diff` reads.

    ``read_annotation`` re-reads an annotation from the build's source (diff reads pixels only
    for frames whose hashes differ).
    """

    def __init__(self, writer, read_annotation) -> None:
        camera = json.loads(json.dumps(writer.camera.to_dict(), default=_plain))
        self.manifest = {"frames": writer.frames, "camera": camera,
                         "config": json.loads(json.dumps(writer.config, default=_plain))}
        self.names = tuple(writer.names)
        self.splits = writer.splits
        self.ref = f"{writer.name}@{writer.version}"
        self._read = read_annotation

    def read_annotation(self, frame_id: str) -> Annotation | None:
        if not self.manifest["frames"].get(frame_id, {}).get("annotated"):
            return None
        return self._read(frame_id)


def check_against_parent(writer, parent_ds, read_annotation) -> tuple[str, str]:
    """Diff the pending version against its parent; refuse a wrong bump; the changelog text."""
    report = diff(parent_ds, _PendingVersion(writer, read_annotation))
    bump = required_bump(
        report, parent_schema=schema_of(parent_ds.manifest["frames"], parent_ds.names,
                                        parent_ds.manifest["format"]),
        schema=schema_of(writer.frames, writer.names))
    reasons = report.reasons()
    if parent_schema_differs(parent_ds, writer):
        reasons.insert(0, "the stored array kinds changed (schema)")
    check_version(parent_ds.version, writer.version, bump, reasons)
    changelog = (f"A {bump} change from {parent_ds.version} (rules: "
                 f"docs/building-and-exporting.md).\n\n{report.to_markdown()}\n")
    return bump, changelog


def parent_schema_differs(parent_ds, writer) -> bool:
    return (schema_of(parent_ds.manifest["frames"], parent_ds.names, parent_ds.manifest["format"])
            != schema_of(writer.frames, writer.names))


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(type(value).__name__)


# -- build ------------------------------------------------------------------------------------

@dataclass
class BuildResult:
    """What ``nyud build`` made."""

    name: str
    version: str
    parent: str | None
    bump: str
    content_hash: str
    frames: int
    annotated: int
    changelog: str
    splits: list[dict]
    notes: list[str] = field(default_factory=list)
    extents: int = 0

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("name", "version", "parent", "bump", "content_hash",
                                               "frames", "annotated", "extents", "changelog",
                                               "splits", "notes")}


def build(frames_dir: str | Path, annotations_dir: str | Path, *, name: str, version: str,
          store: DatasetStore, parent: str | None = None,
          splits: SplitConfig | str | Path | None = None, all_frames: bool = False,
          allow_scene_overlap: bool = False, camera: CameraParams | None = None,
          extents: str | Path | None = None, completion: str | Path | None = None) -> BuildResult:
    """Build dataset version ``name@version`` from frames and annotations.

    Parameters
    ----------
    frames_dir
        Output of ``nyud extract`` / ``nyud fill``.
    annotations_dir
        Output of ``nyud labelme import`` (vocabulary + per-frame labels and support).
    parent
        The version this one derives from; default: the latest existing version, if any.
    splits
        A split configuration (:class:`nyud.splits.SplitConfig`, a JSON file, a preset name)
        or ``None`` for the default scene-disjoint 60/40 split.
    all_frames
        Also store frames that have no annotation.
    allow_scene_overlap
        Accept split sets that put one scene in two parts.
    camera
        Camera parameters to record (default: ``FRAMES/camera.json``, else NYU V2's).
    extents
        A folder of support-extent masks ``<scene_id>/<depth stem>.npz`` (key ``extent``, bool
        of the frame's size; ``nyud.synth.extent.write_extents``), stored as the frames' extra
        ground truth ``extent`` (``DatasetVersion.read_extent``) for the frames that have one.

    Raises
    ------
    DatasetError
        Wrong version bump, nothing changed, missing parent, existing version.
    InputFormatError, ValidationError
        Bad inputs, naming the file and frame.
    """
    from nyud.progress import track

    config = splits if isinstance(splits, SplitConfig) else load_config(splits)
    if allow_scene_overlap and not config.allow_scene_overlap:
        config = replace(config, allow_scene_overlap=True)  # never modify the caller's config
    parse_version(version)
    check_dataset_name(name)
    existing = store.versions(name)
    notes: list[str] = []
    if parent is None and existing:
        parent = existing[-1]
        notes.append(f"parent defaults to the latest version, {parent}")
    if parent is not None:
        if parent not in existing:
            raise DatasetError("parent version does not exist", path=store.root / name,
                               field="parent", expected=f"one of {existing}", got=parent)
        plausible_successor(parent, version)
    inputs = gather_inputs(frames_dir, annotations_dir, all_frames=all_frames)
    if camera is not None:
        inputs.camera = camera
    split_sets = make_splits(config, inputs.frame_ids, inputs.scene_of,
                             classes_of=lambda class_set: frame_classes(inputs, class_set))
    if inputs.unannotated:
        notes.append(f"{len(inputs.unannotated)} frame(s) without annotation left out "
                     "(use --all-frames to keep them)")
    completion_of: dict[str, Path] = {}
    if completion is not None:
        completion_of, strangers = extent_files(completion, inputs.frame_ids, label="completion")
        for fid, path in completion_of.items():  # fail before writing anything
            read_completion_file(path, fid)
        notes.append(f"{len(completion_of)} of {len(inputs.frame_ids)} frame(s) have scene-completion "
                     "ground truth")
    extent_of: dict[str, Path] = {}
    if extents is not None:
        extent_of, strangers = extent_files(extents, inputs.frame_ids)
        for fid, path in extent_of.items():  # fail before writing anything
            read_extent_file(path, fid)
        notes.append(f"{len(extent_of)} of {len(inputs.frame_ids)} frame(s) have extent ground truth")
        if strangers:
            notes.append(f"{len(strangers)} extent file(s) of frames not in the build ignored, "
                         f"e.g. {strangers[0]}")
    build_config = {
        "builder": "nyud build",
        "inputs": {"frames": str(frames_dir), "annotations": str(annotations_dir)},
        "all_frames": all_frames,
        "splits": config.to_dict(),
    }
    if extents is not None:
        build_config["inputs"]["extents"] = str(extents)
    if completion is not None:
        build_config["inputs"]["completion"] = str(completion)
    provenance = raw_filenames(inputs.sidecars)
    if provenance:
        build_config["nyu_mat"] = provenance
    bump = "initial"
    changelog = ""
    parent_ds = store.open(name, parent) if parent is not None else None
    try:
        with store.create(name, version, names=inputs.names, camera=inputs.camera, parent=parent,
                          config=build_config) as writer:
            for frame, annotation in track(iter_inputs(inputs), total=len(inputs.frame_ids),
                                           desc="build"):
                extras = None
                if frame.frame_id in extent_of:
                    extras = {EXTENT_KEY: read_extent_file(
                        extent_of[frame.frame_id], frame.frame_id, (frame.height, frame.width))}
                if frame.frame_id in completion_of:
                    extras = {**(extras or {}),
                              **read_completion_file(completion_of[frame.frame_id], frame.frame_id)}
                writer.add_frame(frame, annotation, extras=extras)
            writer.set_splits(split_sets)
            if parent_ds is not None:
                from nyud.annotations import io as ann_io

                bump, changelog = check_against_parent(
                    writer, parent_ds,
                    lambda fid: ann_io.read_annotation(inputs.annotations_dir, fid, inputs.names))
            else:
                changelog = (f"- First version of {name}: {len(inputs.frame_ids)} frames, "
                             f"{len(inputs.annotated)} annotated, {len(inputs.names)} class names, "
                             f"split sets {', '.join(split_sets) or 'none'}.\n")
            writer.changelog = changelog
            unfilled = [f for f, e in writer.frames.items() if "filled_depth" not in e["arrays"]]
            if unfilled:
                notes.append(f"{len(unfilled)} frame(s) have no filled depth (run `nyud fill` "
                             f"first for NYU's in-painted 'depths'), e.g. {unfilled[0]}")
    finally:
        if parent_ds is not None:
            parent_ds.close()
    with store.open(name, version) as ds:
        content_hash = ds.content_hash
    return BuildResult(name=name, version=version, parent=parent, bump=bump,
                       content_hash=content_hash, frames=len(inputs.frame_ids),
                       annotated=len(inputs.annotated), changelog=changelog,
                       splits=summarise(split_sets, inputs.scene_of), notes=notes,
                       extents=len(extent_of))


def resplit(store: DatasetStore, name: str, version: str, new_version: str,
            config: SplitConfig) -> BuildResult:
    """A new version of ``name@version`` with the split sets of ``config`` (``nyud split``).

    Frames and annotations are copied unchanged, so this is a patch change (checked like any
    build); the CHANGELOG lists the split changes.
    """
    from nyud.progress import track

    with store.open(name, version) as src:
        plausible_successor(src.version, new_version)
        scene_of = {f: e.get("scene_id") or f.partition("/")[0]
                    for f, e in src.manifest["frames"].items()}
        made = make_splits(config, src.frame_ids, scene_of,
                           classes_of=lambda class_set: dataset_frame_classes(src, class_set))
        build_config = dict(src.config)
        build_config["splits"] = config.to_dict()
        build_config["resplit_from"] = src.version
        with store.create(name, new_version, names=src.names, camera=src.camera,
                          parent=src.version, config=build_config) as writer:
            for fid in track(src.frame_ids, total=len(src), desc="copy"):
                # extra ground truth (extent masks) travels with its frame
                writer.add_frame(src.read_frame(fid), src.read_annotation(fid),
                                 extras=src.read_extras(fid) or None)
            writer.set_splits(made)
            bump, writer.changelog = check_against_parent(writer, src, src.read_annotation)
        annotated = writer.annotated
    with store.open(name, new_version) as ds:
        content_hash = ds.content_hash
    return BuildResult(name=name, version=new_version, parent=version, bump=bump,
                       content_hash=content_hash, frames=len(scene_of), annotated=annotated,
                       changelog=writer.changelog, splits=summarise(made, scene_of))
