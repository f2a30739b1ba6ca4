"""``nyud labelme import``: a folder of LabelMe files (+ support files) -> an annotation folder.

Per file (:func:`import_file`):

1. parse (:func:`nyud.annotations.labelme.parse_file`; problems are collected, never raised);
2. map every object name to the vocabulary (:func:`nyud.annotations.names.normalize_name`,
   default vocabulary: NYU V2's 894 names so that the 40/13/4/20-class mappings apply).
   Unknown names are listed in the report and painted unlabelled (0), or appended to the
   vocabulary with ``extend_vocabulary=True``;
3. number instances within each class (:func:`assign_instances`): ``cup2`` is instance 2 of
   ``cup``; all objects with the same name (and, in labelme JSON, the same ``group_id``) are one
   instance; unnumbered names get the smallest numbers not written explicitly, in order of
   first appearance;
4. rasterise and composite (:func:`nyud.annotations.labelme.composite`, overlap rule
   ``later`` or ``smaller``);
5. attach support relations from ``SUPPORT/<scene>/<stem>.json`` (names resolved like the
   objects' names) and validate them (:func:`nyud.annotations.support.validate_support`).

One bad file never stops the import: it is listed in the report and skipped; ``strict=True``
turns the first problem (error or warning) into an exception instead.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2

from nyud import progress
from nyud.annotations import vocab
from nyud.annotations.io import frame_path, write_annotation, write_vocabulary
from nyud.annotations.labelme import (
    IGNORE_NAMES,
    OVERLAP_RULES,
    ParsedFile,
    Problem,
    parse_file,
    rasterize,
)
from nyud.annotations.names import NameMatch, clean, normalize_name
from nyud.errors import InputFormatError, UserError
from nyud.io import atomic_write_text
from nyud.records import Annotation, RegionKey, SupportRelation

REPORT_FILE = "import-report.json"
MAX_INSTANCE = 65535


@dataclass
class FileReport:
    """What happened to one LabelMe file."""

    path: str
    frame_id: str | None
    imported: bool
    objects: int = 0
    deleted: int = 0
    relations: int = 0
    problems: list[Problem] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"path": self.path, "frame_id": self.frame_id, "imported": self.imported,
                "objects": self.objects, "deleted": self.deleted, "relations": self.relations,
                "problems": [p.to_dict() for p in self.problems]}


@dataclass
class ImportReport:
    """The import report: every file, every problem, every unknown or rewritten name."""

    files: list[FileReport] = field(default_factory=list)
    #: unknown name (cleaned) -> where it occurred ("path: object ...")
    unknown_names: dict[str, list[str]] = field(default_factory=dict)
    #: cleaned name -> [vocabulary name, rule] for names that were not an exact match
    renamed: dict[str, list[str]] = field(default_factory=dict)
    #: problems not tied to one LabelMe file (e.g. support files without an annotation)
    other_problems: list[Problem] = field(default_factory=list)
    overlap: str = "later"
    vocabulary_size: int = 0
    appended_names: list[str] = field(default_factory=list)

    @property
    def problems(self) -> list[Problem]:
        return [p for f in self.files for p in f.problems] + self.other_problems

    @property
    def imported(self) -> int:
        return sum(f.imported for f in self.files)

    @property
    def skipped(self) -> int:
        return sum(not f.imported for f in self.files)

    def summary(self) -> str:
        errors = sum(p.severity == "error" for p in self.problems)
        warnings = len(self.problems) - errors
        return (f"imported {self.imported} file(s), skipped {self.skipped}; {errors} error(s), "
                f"{warnings} warning(s); {len(self.unknown_names)} unknown name(s)")

    def to_dict(self) -> dict:
        return {"schema": "nyud.labelme-import-report/1", "summary": self.summary(),
                "overlap": self.overlap, "imported": self.imported, "skipped": self.skipped,
                "vocabulary_size": self.vocabulary_size, "appended_names": self.appended_names,
                "unknown_names": self.unknown_names, "renamed": self.renamed,
                "problems": [p.to_dict() for p in self.problems],
                "files": [f.to_dict() for f in self.files]}


class Vocabulary:
    """A growing name vocabulary (NYU V2's 894 names by default)."""

    def __init__(self, names: Sequence[str] | None = None, extend: bool = False):
        self.names = list(vocab.names if names is None else names)
        self.ids = {n: k for k, n in enumerate(self.names, start=1)}
        self.extend = extend
        self.appended: list[str] = []
        self._cache: dict[str, NameMatch] = {}

    def match(self, raw: str) -> NameMatch:
        match = self._cache.get(raw)
        if match is None:
            match = normalize_name(raw, self.ids)
            if match.name is None and self.extend and match.cleaned:
                self.names.append(match.cleaned)
                self.ids[match.cleaned] = len(self.names)
                self.appended.append(match.cleaned)
                match = normalize_name(raw, self.ids)
            self._cache[raw] = match
        return match


def frame_id_of(path: Path) -> str:
    """``<scene>/<stem>`` of a LabelMe file ``.../<scene>/<stem>.xml``."""
    return f"{path.parent.name}/{path.stem}"


def assign_instances(groups: Sequence[tuple[int, object]]) -> list[int]:
    """Instance number of each ``(label, group)``: explicit numbers kept, others numbered.

    ``group`` is ``("n", k)`` for an explicit instance number ``k`` (``cup2``) or any other
    hashable key; equal ``(label, group)`` pairs get the same instance. Groups without a number
    get the smallest positive numbers not used explicitly in their class, in order of first
    appearance. Label 0 gets instance 0.
    """
    taken: dict[int, set[int]] = {}
    for label, group in groups:
        if label and isinstance(group, tuple) and group and group[0] == "n":
            taken.setdefault(label, set()).add(group[1])
    numbered: dict[tuple[int, object], int] = {}
    next_free: dict[int, int] = {}
    out = []
    for label, group in groups:
        if not label:
            out.append(0)
            continue
        if isinstance(group, tuple) and group and group[0] == "n":
            out.append(group[1])
            continue
        key = (label, group)
        if key not in numbered:
            used = taken.setdefault(label, set())
            k = next_free.get(label, 1)
            while k in used:
                k += 1
            used.add(k)
            next_free[label] = k + 1
            numbered[key] = k
        out.append(numbered[key])
    return out


@dataclass
class _Resolved:
    annotation: Annotation
    #: cleaned raw name ("cup2", "chair") -> region, for resolving support names
    by_name: dict[str, RegionKey]


def _group_of(shape, match: NameMatch, report_where: str, file_report: FileReport,
              path: str) -> object:
    if match.instance is not None:
        if 1 <= match.instance <= MAX_INSTANCE:
            return ("n", match.instance)
        file_report.problems.append(Problem(path, f"instance number {match.instance} out of range "
                                            f"1..{MAX_INSTANCE}; numbered automatically",
                                            report_where, "warning"))
    if shape.group is not None:
        return ("g", repr(shape.group), match.cleaned)
    if shape.own_instance:
        return ("s", id(shape))
    return ("u", match.cleaned)


def _annotate(parsed: ParsedFile, frame_id: str, vocabulary: Vocabulary, report: ImportReport,
              file_report: FileReport, overlap: str) -> _Resolved:
    path = str(parsed.path)
    labels_groups: list[tuple[int, object]] = []
    for shape in parsed.shapes:
        if shape.name.strip().lower() in IGNORE_NAMES or clean(shape.name) in IGNORE_NAMES:
            labels_groups.append((0, None))
            continue
        match = vocabulary.match(shape.name)
        if match.name is None:
            report.unknown_names.setdefault(match.cleaned, []).append(f"{path}: {shape.where}")
            file_report.problems.append(Problem(path, f"unknown name {shape.name!r} "
                                                "(painted unlabelled; see --extend-vocabulary)",
                                                shape.where, "warning"))
            labels_groups.append((0, None))
            continue
        if match.rule != "exact":
            report.renamed.setdefault(match.cleaned, [match.name, match.rule])
        labels_groups.append((vocabulary.ids[match.name],
                              _group_of(shape, match, shape.where, file_report, path)))
    instances = assign_instances(labels_groups)
    keys = [(lab, inst) for (lab, _), inst in zip(labels_groups, instances)]
    labels, inst_map = rasterize(parsed.shapes, keys, parsed.height, parsed.width, overlap)
    by_name: dict[str, RegionKey] = {}
    for shape, key in zip(parsed.shapes, keys):
        if key[0]:
            by_name.setdefault(clean(shape.name), RegionKey(*key))
    annotation = Annotation(labels, inst_map, tuple(vocabulary.names), frame_id=frame_id)
    file_report.objects = sum(1 for k in keys if k[0])
    return _Resolved(annotation, by_name)


def read_support_file(path: Path, frame_id: str | None = None) -> tuple[list[dict], list[Problem]]:
    """The relation entries of a support JSON ``{"frame_id", "relations": [...]}``.

    A ``frame_id`` inside the file that differs from the one its path gives is reported.
    """
    problems: list[Problem] = []
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        return [], [Problem(str(path), f"cannot read support file ({exc})")]
    if not text.strip():
        return [], [Problem(str(path), "empty support file")]
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        return [], [Problem(str(path), f"malformed JSON ({exc})")]
    except RecursionError:
        return [], [Problem(str(path), "malformed JSON (nested too deeply)")]
    relations = doc.get("relations") if isinstance(doc, dict) else None
    if not isinstance(relations, list):
        return [], [Problem(str(path), "expected an object with a 'relations' list")]
    stored = doc.get("frame_id")
    if frame_id is not None and stored is not None and stored != frame_id:
        problems.append(Problem(str(path), f"frame_id {stored!r} inside the file differs from "
                                f"{frame_id!r} given by its path; using the path's",
                                severity="warning"))
    entries = []
    for k, rel in enumerate(relations):
        where = f"relation {k}"
        if not isinstance(rel, dict) or not isinstance(rel.get("supported"), str):
            problems.append(Problem(str(path), "relation needs a 'supported' name", where))
            continue
        supporter = rel.get("supporter")
        if supporter is not None and not isinstance(supporter, str):
            problems.append(Problem(str(path), f"'supporter' must be a name or null, got {supporter!r}",
                                    where))
            continue
        if rel.get("type") not in (1, 2):
            problems.append(Problem(str(path), f"support type must be 1 (from below) or 2 (from "
                                    f"behind), got {rel.get('type')!r}", where))
            continue
        entries.append({"where": where, **rel})
    return entries, problems


def _resolve_region(name: str, resolved: _Resolved, vocabulary: Vocabulary) -> RegionKey | None:
    key = resolved.by_name.get(clean(name))
    if key is not None:
        return key
    match = vocabulary.match(name)
    if match.name is None:
        return None
    label = vocabulary.ids[match.name]
    present = {k for k in resolved.by_name.values() if k.label == label}
    if match.instance is not None:
        key = RegionKey(label, match.instance)
        return key if key in present else None
    return next(iter(present)) if len(present) == 1 else None


def attach_support(resolved: _Resolved, support_path: Path, vocabulary: Vocabulary,
                   file_report: FileReport) -> Annotation:
    """Add the relations of a support file to an annotation; bad relations are reported, dropped."""
    from nyud.annotations.support import validate_support

    entries, problems = read_support_file(support_path, resolved.annotation.frame_id)
    file_report.problems.extend(problems)
    relations = []
    for entry in entries:
        supported = _resolve_region(entry["supported"], resolved, vocabulary)
        supporter_name = entry.get("supporter")
        supporter = None if supporter_name is None else _resolve_region(supporter_name, resolved,
                                                                         vocabulary)
        missing = [n for n, k in ((entry["supported"], supported), (supporter_name, supporter))
                   if n is not None and k is None]
        if missing:
            file_report.problems.append(Problem(
                str(support_path), f"names no object of the annotation: {', '.join(map(repr, missing))}",
                entry["where"]))
            continue
        if supporter == supported:
            file_report.problems.append(Problem(str(support_path), f"{entry['supported']!r} "
                                                "cannot support itself", entry["where"]))
            continue
        relations.append(SupportRelation(supported, supporter, entry["type"]))
    annotation = resolved.annotation
    candidate = Annotation(annotation.labels, annotation.instances, annotation.names,
                           tuple(relations), frame_id=annotation.frame_id)
    issues = validate_support(candidate)
    bad = set()
    for issue in issues:
        file_report.problems.append(Problem(str(support_path), issue.message, issue.where))
        if issue.relation is not None:
            bad.add(issue.relation)
    kept = tuple(r for k, r in enumerate(relations) if k not in bad)
    file_report.relations = len(kept)
    return Annotation(annotation.labels, annotation.instances, annotation.names, kept,
                      frame_id=annotation.frame_id)


def find_labelme_files(folder: Path) -> list[Path]:
    """Every ``*.xml`` / ``*.json`` below ``folder`` (hidden files skipped), sorted."""
    files = [p for p in folder.rglob("*") if p.suffix.lower() in (".xml", ".json")
             and p.is_file() and not any(part.startswith(".") for part in p.relative_to(folder).parts)]
    return sorted(files)


def iter_import(labelme_dir: str | Path, *, support_dir: str | Path | None = None,
                overlap: str = "later", strict: bool = False, extend_vocabulary: bool = False,
                vocabulary: Sequence[str] | None = None,
                report: ImportReport | None = None) -> Iterator[Annotation]:
    """Import a LabelMe folder lazily, one annotation per good file (see the module docstring).

    Yields annotations whose ``names`` is the vocabulary *so far*; with ``extend_vocabulary``
    later files may append names (earlier labels stay valid, names only grow at the end).
    ``report`` (if given) is filled as files are processed.

    Raises
    ------
    UserError
        If the folder does not exist, or (``strict``) at the first problem.
    """
    labelme_dir = Path(labelme_dir)
    if overlap not in OVERLAP_RULES:
        raise UserError("unknown overlap rule", field="overlap", expected=OVERLAP_RULES, got=overlap)
    if not labelme_dir.is_dir():
        raise UserError("LabelMe folder not found", path=labelme_dir)
    support_dir = Path(support_dir) if support_dir is not None else None
    if support_dir is not None and not support_dir.is_dir():
        raise UserError("support folder not found", path=support_dir)
    report = report if report is not None else ImportReport()
    report.overlap = overlap
    names = Vocabulary(vocabulary, extend=extend_vocabulary)
    seen: dict[str, str] = {}
    files = find_labelme_files(labelme_dir)
    for path in progress.track(files, total=len(files), desc="labelme import"):
        frame_id = frame_id_of(path)
        file_report = FileReport(str(path), frame_id, imported=False)
        report.files.append(file_report)
        if frame_id in seen:
            file_report.problems.append(Problem(str(path), f"second file for frame {frame_id} "
                                                f"(first: {seen[frame_id]}); skipped"))
        else:
            parsed = parse_file(path)
            file_report.problems.extend(parsed.problems)
            file_report.deleted = parsed.deleted
            if parsed.height is not None:
                seen[frame_id] = str(path)
                try:
                    resolved = _annotate(parsed, frame_id, names, report, file_report, overlap)
                    annotation = resolved.annotation
                    if support_dir is not None:
                        support_path = support_dir / frame_id.split("/")[0] / (path.stem + ".json")
                        if support_path.is_file():
                            annotation = attach_support(resolved, support_path, names, file_report)
                    file_report.imported = True
                except (cv2.error, ValueError, OverflowError, MemoryError) as exc:
                    # content no check above anticipated must not stop the other files
                    file_report.problems.append(Problem(str(path), f"cannot rasterise ({exc}); "
                                                        "file skipped"))
        if strict and file_report.problems:
            raise _strict_error(file_report.problems[0])
        if file_report.imported:
            yield annotation
    if support_dir is not None:
        for extra in sorted(support_dir.rglob("*.json")):
            if f"{extra.parent.name}/{extra.stem}" not in seen:
                report.other_problems.append(Problem(str(extra), "support file without a LabelMe "
                                                     "annotation of the same frame; ignored",
                                                     severity="warning"))
                if strict:
                    raise _strict_error(report.other_problems[-1])
    report.vocabulary_size = len(names.names)
    report.appended_names = list(names.appended)
    if not report.files:
        report.other_problems.append(Problem(str(labelme_dir), "no .xml or .json files found"))
        if strict:
            raise InputFormatError("--strict: no .xml or .json files found", path=labelme_dir)


def _strict_error(problem: Problem) -> InputFormatError:
    """The ``--strict`` error of a problem, naming its file once."""
    what = f"{problem.object}: " if problem.object else ""
    return InputFormatError(f"--strict: {what}{problem.severity}: {problem.message}", path=problem.path)


def import_labelme(labelme_dir: str | Path, **options) -> tuple[dict[str, Annotation], ImportReport]:
    """Import a LabelMe folder into memory: ``({frame_id: Annotation}, report)``.

    All annotations share the final vocabulary. Options as :func:`iter_import`.
    """
    report = ImportReport()
    annotations = list(iter_import(labelme_dir, report=report, **options))
    if not annotations:
        return {}, report
    names = annotations[-1].names
    out = {}
    for a in annotations:
        if a.names != names:  # the vocabulary grew after this file: same labels, longer names
            a = Annotation(a.labels, a.instances, names, a.support, frame_id=a.frame_id)
        out[a.frame_id] = a
    return out, report


def import_labelme_folder(labelme_dir: str | Path, out_dir: str | Path,
                          **options) -> ImportReport:
    """Import a LabelMe folder and write an annotation folder (streaming, one file at a time).

    Writes ``OUT/<scene>/<stem>.npz`` per imported file, ``OUT/vocabulary.json`` and
    ``OUT/import-report.json``. With ``strict=True`` the import is all or nothing: it is
    written to a staging folder beside ``OUT`` and moved into place only when every file
    passed; at the first problem the staging folder is removed and ``OUT`` is exactly as it was
    (a new ``OUT`` is not created).
    """
    out_dir = Path(out_dir)
    if not options.get("strict"):
        return _write_import(labelme_dir, out_dir, options)
    import os
    import shutil
    import tempfile

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.import-", dir=out_dir.parent))
    try:
        vocabulary_file = out_dir / "vocabulary.json"
        if vocabulary_file.is_file():  # the staged import must extend the existing vocabulary
            shutil.copy2(vocabulary_file, staging / "vocabulary.json")
        report = _write_import(labelme_dir, staging, options)
        for source in sorted(p for p in staging.rglob("*") if p.is_file()):
            target = out_dir / source.relative_to(staging)
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(source, target)
        return report
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _write_import(labelme_dir: str | Path, out_dir: Path, options: dict) -> ImportReport:
    report = ImportReport()
    base = options.get("vocabulary")
    vocabulary_path = out_dir / "vocabulary.json"
    created = [] if vocabulary_path.exists() else [vocabulary_path]
    write_vocabulary(out_dir, list(vocab.names if base is None else base))
    names: Sequence[str] = ()
    try:
        for annotation in iter_import(labelme_dir, report=report, **options):
            target = frame_path(out_dir, annotation.frame_id)
            existed = target.exists()
            write_annotation(out_dir, annotation)
            if not existed:
                created.append(target)
            names = annotation.names
    except UserError:
        # a bad folder: take back what this run created, keep what was there before
        for path in reversed(created):
            path.unlink(missing_ok=True)
        raise
    if names:
        write_vocabulary(out_dir, names)  # only ever extends the vocabulary written first
    atomic_write_text(out_dir / REPORT_FILE, json.dumps(report.to_dict(), indent=1) + "\n")
    return report
