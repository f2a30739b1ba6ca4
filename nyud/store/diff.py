"""Differences between two dataset versions (what ``nyud diff`` prints, and what changelogs say)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nyud.records import Annotation
from nyud.store.encoding import ANNOTATION_ARRAYS, EXTRA_PREFIX, FRAME_ARRAYS
from nyud.store.version import DatasetVersion, provenance_of


@dataclass
class LabelChange:
    """A frame whose annotation differs: how many pixels changed label or instance."""

    frame_id: str
    changed_pixels: int
    support_changed: bool
    annotation_added: bool = False
    annotation_removed: bool = False


@dataclass
class DiffReport:
    """Differences from version ``a`` to version ``b``."""

    a: str
    b: str
    added_frames: list[str] = field(default_factory=list)
    removed_frames: list[str] = field(default_factory=list)
    changed_frames: list[str] = field(default_factory=list)   # images/depth/metadata changed
    label_changes: list[LabelChange] = field(default_factory=list)
    split_changes: dict[str, dict[str, dict[str, list[str]]]] = field(default_factory=dict)
    vocabulary_added: list[str] = field(default_factory=list)
    vocabulary_removed: list[str] = field(default_factory=list)
    vocabulary_renumbered: bool = False   # an existing name got a different label id
    # the names that moved ("'chair' 3 -> 4") and the names replaced in place ("'sofa' -> 'couch'")
    vocabulary_moved: list[str] = field(default_factory=list)
    vocabulary_renamed: list[str] = field(default_factory=list)
    camera_changed: bool = False
    # image/depth array kinds of frames in both versions: kind -> frame ids that lost / gained it
    arrays_removed: dict[str, list[str]] = field(default_factory=dict)
    arrays_added: dict[str, list[str]] = field(default_factory=dict)
    # frames whose file provenance (raw file names, accelData kept in config["nyu_mat"]) changed
    provenance_changed: list[str] = field(default_factory=list)
    # extra ground truth (e.g. "extent") of frames in both versions: extra name -> frame ids
    extras_added: dict[str, list[str]] = field(default_factory=dict)
    extras_removed: dict[str, list[str]] = field(default_factory=dict)
    extras_changed: dict[str, list[str]] = field(default_factory=dict)

    @property
    def empty(self) -> bool:
        return not (self.added_frames or self.removed_frames or self.changed_frames or self.label_changes
                    or self.split_changes or self.vocabulary_added or self.vocabulary_removed
                    or self.vocabulary_renumbered or self.vocabulary_renamed
                    or self.camera_changed or self.extras_added or self.extras_removed
                    or self.extras_changed or self.arrays_removed or self.arrays_added
                    or self.provenance_changed)

    def kind(self) -> str:
        """The semantic-version part this change calls for: ``major``, ``minor``, ``patch`` or ``none``.

        Removed frames, annotations or arrays (e.g. one frame's ``filled_depth``), removed,
        renamed or renumbered vocabulary names, removed extra ground truth: major (existing
        users' code, label ids or names break); new frames, annotations, arrays, names or extra
        ground truth: minor; corrected labels, data, extras, provenance or splits: patch. A
        change of the storage schema itself is also major; the builder decides that one
        (:func:`nyud.build.required_bump`).
        """
        if (self.removed_frames or self.vocabulary_removed or self.vocabulary_renumbered
                or self.vocabulary_renamed or self.extras_removed or self.arrays_removed
                or any(c.annotation_removed for c in self.label_changes)):
            return "major"
        if (self.added_frames or any(c.annotation_added for c in self.label_changes)
                or self.vocabulary_added or self.extras_added or self.arrays_added):
            return "minor"
        if self.empty:
            return "none"
        return "patch"

    def to_markdown(self) -> str:
        lines = []

        def section(title: str, items: list[str]) -> None:
            if items:
                lines.append(f"- {title} ({len(items)}): " + ", ".join(items[:20])
                             + (" ..." if len(items) > 20 else ""))

        section("added frames", self.added_frames)
        section("removed frames", self.removed_frames)
        section("frames with changed images or depth", self.changed_frames)
        section("frames with new annotations",
                [c.frame_id for c in self.label_changes if c.annotation_added])
        section("frames whose annotation was removed",
                [c.frame_id for c in self.label_changes if c.annotation_removed])
        section("frames with changed labels",
                [f"{c.frame_id} ({c.changed_pixels} px{', support' if c.support_changed else ''})"
                 for c in self.label_changes if not (c.annotation_added or c.annotation_removed)])
        for title, table in (("added", self.extras_added), ("removed", self.extras_removed),
                             ("corrected", self.extras_changed)):
            for name, ids in sorted(table.items()):
                section(f"extra ground truth '{name}' {title}", ids)
        for title, table in (("lost", self.arrays_removed), ("gained", self.arrays_added)):
            for name, ids in sorted(table.items()):
                section(f"frames that {title} their '{name}' array", ids)
        section("frames with changed file provenance (raw file names, accelData)",
                self.provenance_changed)
        section("vocabulary names added", self.vocabulary_added)
        section("vocabulary names removed", self.vocabulary_removed)
        section("vocabulary names renamed (same label id)", self.vocabulary_renamed)
        section("vocabulary renumbered (label ids of existing names changed)", self.vocabulary_moved)
        for set_name, parts in self.split_changes.items():
            for part, change in parts.items():
                section(f"split {set_name}/{part}: added", change.get("added", []))
                section(f"split {set_name}/{part}: removed", change.get("removed", []))
        if self.camera_changed:
            lines.append("- camera parameters changed")
        return "\n".join(lines) if lines else "- no changes"

    def reasons(self, limit: int = 3) -> list[str]:
        """Short phrases naming what changed, largest change first (for refusals)."""
        out = []

        def some(ids) -> str:
            ids = list(ids)
            return ", ".join(ids[:limit]) + (f" and {len(ids) - limit} more" if len(ids) > limit else "")

        if self.removed_frames:
            out.append(f"{len(self.removed_frames)} frame(s) removed ({some(self.removed_frames)})")
        removed_ann = [c.frame_id for c in self.label_changes if c.annotation_removed]
        if removed_ann:
            out.append(f"{len(removed_ann)} annotation(s) removed ({some(removed_ann)})")
        for name, ids in sorted(self.arrays_removed.items()):
            out.append(f"'{name}' removed from {len(ids)} frame(s) ({some(ids)})")
        for name, ids in sorted(self.extras_removed.items()):
            out.append(f"extra '{name}' removed from {len(ids)} frame(s) ({some(ids)})")
        if self.vocabulary_removed:
            out.append(f"names removed ({some(self.vocabulary_removed)})")
        if self.vocabulary_renamed:
            out.append(f"names renamed ({some(self.vocabulary_renamed)})")
        if self.vocabulary_moved:
            out.append(f"names renumbered ({some(self.vocabulary_moved)})")
        if self.added_frames:
            out.append(f"{len(self.added_frames)} frame(s) added ({some(self.added_frames)})")
        added_ann = [c.frame_id for c in self.label_changes if c.annotation_added]
        if added_ann:
            out.append(f"{len(added_ann)} annotation(s) added ({some(added_ann)})")
        for name, ids in sorted(self.arrays_added.items()):
            out.append(f"'{name}' added to {len(ids)} frame(s) ({some(ids)})")
        for name, ids in sorted(self.extras_added.items()):
            out.append(f"extra '{name}' added to {len(ids)} frame(s) ({some(ids)})")
        if self.vocabulary_added:
            out.append(f"names added ({some(self.vocabulary_added)})")
        if self.changed_frames:
            out.append(f"{len(self.changed_frames)} frame(s) with changed images/depth ({some(self.changed_frames)})")
        relabelled = [c.frame_id for c in self.label_changes if not (c.annotation_added or c.annotation_removed)]
        if relabelled:
            out.append(f"{len(relabelled)} frame(s) with changed labels ({some(relabelled)})")
        for name, ids in sorted(self.extras_changed.items()):
            out.append(f"extra '{name}' corrected in {len(ids)} frame(s) ({some(ids)})")
        if self.provenance_changed:
            out.append(f"provenance of {len(self.provenance_changed)} frame(s) changed "
                       f"({some(self.provenance_changed)})")
        if self.split_changes:
            changed = [f"{name} ({'/'.join(parts)})" for name, parts in self.split_changes.items()]
            out.append(f"split sets changed: {some(changed)}")
        if self.camera_changed:
            out.append("camera parameters changed")
        return out


def _image_part(entry: dict) -> dict:
    """Hashes of the frame's images and depths."""
    return {k: v for k, v in entry["arrays"].items() if k in FRAME_ARRAYS}


def _extras_part(entry: dict) -> dict:
    """Hashes of the frame's extra ground truth, by extra name."""
    return {k[len(EXTRA_PREFIX):]: v for k, v in entry["arrays"].items() if k.startswith(EXTRA_PREFIX)}


def _annotation_part(entry: dict) -> dict:
    return {k: v for k, v in entry["arrays"].items() if k in ANNOTATION_ARRAYS}


def _frame_provenance(provenance: dict, fid: str) -> dict:
    return {key: table.get(fid) for key, table in provenance.items() if isinstance(table, dict)}


def vocabulary_changes(names_a: tuple[str, ...], names_b: tuple[str, ...]) -> dict:
    """How vocabulary ``b`` relates to ``a``: added, removed, renamed and moved names.

    A *rename* is a name of ``a`` replaced at the same label id by a name that ``a`` did not
    have (``sofa`` -> ``couch``); a *move* is a name both have under different label ids.
    """
    in_a, in_b = set(names_a), set(names_b)
    renamed = {old: new for old, new in zip(names_a, names_b)
               if old != new and old not in in_b and new not in in_a}
    new_names = set(renamed.values())
    index_b = {name: k for k, name in enumerate(names_b, start=1)}
    moved = [f"'{name}' {k} -> {index_b[name]}" for k, name in enumerate(names_a, start=1)
             if name in index_b and index_b[name] != k]
    return {"added": [n for n in names_b if n not in in_a and n not in new_names],
            "removed": [n for n in names_a if n not in in_b and n not in renamed],
            "renamed": renamed, "moved": moved}


def label_remap(names_a: tuple[str, ...], names_b: tuple[str, ...],
                renamed: dict[str, str] | None = None) -> np.ndarray:
    """Integer table taking label ids of vocabulary ``a`` to those of ``b``, by name.

    ``table[0] = 0`` (unlabelled); a name of ``a`` that ``b`` lacks (and that was not renamed)
    maps to an id no label of ``b`` has, so its pixels count as changed. Comparing
    ``table[labels_a]`` with ``labels_b`` compares labels by name in one integer lookup.
    """
    renamed = renamed or {}
    index_b = {name: k for k, name in enumerate(names_b, start=1)}
    table = np.zeros(len(names_a) + 1, dtype=np.int64)
    for k, name in enumerate(names_a, start=1):
        target = index_b.get(renamed.get(name, name))
        table[k] = target if target is not None else len(names_b) + k
    return table


def diff(a: DatasetVersion, b: DatasetVersion) -> DiffReport:
    """Compare two versions frame by frame (by hash; pixels are read only for changed labels).

    Labels and support relations are compared by class *name* (through :func:`label_remap`),
    so renumbering or renaming the vocabulary is reported as such, not as changed pixels.
    """
    report = DiffReport(a.ref, b.ref)
    fa, fb = a.manifest["frames"], b.manifest["frames"]
    report.added_frames = [f for f in fb if f not in fa]
    report.removed_frames = [f for f in fa if f not in fb]
    vocab = vocabulary_changes(tuple(a.names), tuple(b.names))
    table = label_remap(tuple(a.names), tuple(b.names), vocab["renamed"])
    identity = tuple(a.names) == tuple(b.names)
    prov_a, prov_b = provenance_of(a.manifest), provenance_of(b.manifest)
    for fid in (f for f in fb if f in fa):
        ea, eb = fa[fid], fb[fid]
        if _image_part(ea) != _image_part(eb) or ea["meta"] != eb["meta"]:
            report.changed_frames.append(fid)
        kinds_a, kinds_b = set(_image_part(ea)), set(_image_part(eb))
        for kind in sorted(kinds_a - kinds_b):
            report.arrays_removed.setdefault(kind, []).append(fid)
        for kind in sorted(kinds_b - kinds_a):
            report.arrays_added.setdefault(kind, []).append(fid)
        if _annotation_part(ea) != _annotation_part(eb) or not identity:
            change = _label_change(a, b, fid, table)
            if change is not None:
                report.label_changes.append(change)
        old, new = _extras_part(ea), _extras_part(eb)
        for name in sorted(set(new) - set(old)):
            report.extras_added.setdefault(name, []).append(fid)
        for name in sorted(set(old) - set(new)):
            report.extras_removed.setdefault(name, []).append(fid)
        for name in sorted(n for n in set(old) & set(new) if old[n] != new[n]):
            report.extras_changed.setdefault(name, []).append(fid)
        if _frame_provenance(prov_a, fid) != _frame_provenance(prov_b, fid):
            report.provenance_changed.append(fid)
    for fid in report.added_frames:
        if fb[fid].get("annotated"):
            report.label_changes.append(LabelChange(fid, 0, False, annotation_added=True))
    report.vocabulary_added = vocab["added"]
    report.vocabulary_removed = vocab["removed"]
    report.vocabulary_renamed = [f"'{old}' -> '{new}'" for old, new in vocab["renamed"].items()]
    report.vocabulary_moved = vocab["moved"]
    report.vocabulary_renumbered = bool(vocab["moved"])
    for set_name in sorted(set(a.splits) | set(b.splits)):
        pa, pb = a.splits.get(set_name, {}), b.splits.get(set_name, {})
        for part in sorted(set(pa) | set(pb)):
            ia, ib = set(pa.get(part, [])), set(pb.get(part, []))
            if ia != ib:
                report.split_changes.setdefault(set_name, {})[part] = {
                    "added": sorted(ib - ia), "removed": sorted(ia - ib)}
    report.camera_changed = a.manifest["camera"] != b.manifest["camera"]
    return report


def _support_by_name(annotation: Annotation, table: np.ndarray | None) -> set:
    def key(region):
        if region is None:
            return None
        label = int(region[0]) if table is None else int(table[region[0]])
        return (label, int(region[1]))

    return {(key(r.supported), key(r.supporter), int(r.type)) for r in annotation.support}


def _label_change(a: DatasetVersion, b: DatasetVersion, fid: str,
                  table: np.ndarray | None = None) -> LabelChange | None:
    ann_a, ann_b = a.read_annotation(fid), b.read_annotation(fid)
    if ann_a is None and ann_b is None:
        return None
    if ann_a is None or ann_b is None:
        return LabelChange(fid, 0, True, annotation_added=ann_a is None, annotation_removed=ann_b is None)
    if table is None:
        table = label_remap(tuple(ann_a.names), tuple(ann_b.names))
    # compare by class *name*: a's ids through the remap table into b's numbering
    changed = (table[ann_a.labels] != ann_b.labels) | (ann_a.instances != ann_b.instances)
    pixels = int(np.count_nonzero(changed))
    support_changed = _support_by_name(ann_a, table) != _support_by_name(ann_b, None)
    if pixels == 0 and not support_changed:
        return None
    return LabelChange(fid, pixels, support_changed)
