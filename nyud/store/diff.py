"""Differences between two dataset versions (what ``nyud diff`` prints, and what changelogs say)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nyud.store.encoding import ANNOTATION_ARRAYS, EXTRA_PREFIX, FRAME_ARRAYS
from nyud.store.version import DatasetVersion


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
    camera_changed: bool = False
    # extra ground truth (e.g. "extent") of frames in both versions: extra name -> frame ids
    extras_added: dict[str, list[str]] = field(default_factory=dict)
    extras_removed: dict[str, list[str]] = field(default_factory=dict)
    extras_changed: dict[str, list[str]] = field(default_factory=dict)

    @property
    def empty(self) -> bool:
        return not (self.added_frames or self.removed_frames or self.changed_frames or self.label_changes
                    or self.split_changes or self.vocabulary_added or self.vocabulary_removed
                    or self.camera_changed or self.extras_added or self.extras_removed
                    or self.extras_changed)

    def kind(self) -> str:
        """The semantic-version part this change calls for: ``major``, ``minor``, ``patch`` or ``none``.

        Removed frames or annotations, removed or renumbered vocabulary names, removed extra
        ground truth:
        major (existing users' code and label ids break); new frames, new annotations, new
        names or new extra ground truth: minor; corrected labels, data, extras or splits: patch. A change of the storage schema itself is also major; the builder
        decides that one (:func:`nyud.build.required_bump`).
        """
        if (self.removed_frames or self.vocabulary_removed or self.vocabulary_renumbered or self.extras_removed
                or any(c.annotation_removed for c in self.label_changes)):
            return "major"
        if (self.added_frames or any(c.annotation_added for c in self.label_changes)
                or self.vocabulary_added or self.extras_added):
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
        section("vocabulary names added", self.vocabulary_added)
        section("vocabulary names removed", self.vocabulary_removed)
        for set_name, parts in self.split_changes.items():
            for part, change in parts.items():
                section(f"split {set_name}/{part}: added", change.get("added", []))
                section(f"split {set_name}/{part}: removed", change.get("removed", []))
        if self.camera_changed:
            lines.append("- camera parameters changed")
        return "\n".join(lines) if lines else "- no changes"


def _image_part(entry: dict) -> dict:
    """Hashes of the frame's images and depths."""
    return {k: v for k, v in entry["arrays"].items() if k in FRAME_ARRAYS}


def _extras_part(entry: dict) -> dict:
    """Hashes of the frame's extra ground truth, by extra name."""
    return {k[len(EXTRA_PREFIX):]: v for k, v in entry["arrays"].items() if k.startswith(EXTRA_PREFIX)}


def _annotation_part(entry: dict) -> dict:
    return {k: v for k, v in entry["arrays"].items() if k in ANNOTATION_ARRAYS}


def diff(a: DatasetVersion, b: DatasetVersion) -> DiffReport:
    """Compare two versions frame by frame (by hash; pixels are read only for changed labels)."""
    report = DiffReport(a.ref, b.ref)
    fa, fb = a.manifest["frames"], b.manifest["frames"]
    report.added_frames = [f for f in fb if f not in fa]
    report.removed_frames = [f for f in fa if f not in fb]
    for fid in (f for f in fb if f in fa):
        ea, eb = fa[fid], fb[fid]
        if _image_part(ea) != _image_part(eb) or ea["meta"] != eb["meta"]:
            report.changed_frames.append(fid)
        if _annotation_part(ea) != _annotation_part(eb) or a.names != b.names:
            change = _label_change(a, b, fid)
            if change is not None:
                report.label_changes.append(change)
        old, new = _extras_part(ea), _extras_part(eb)
        for name in sorted(set(new) - set(old)):
            report.extras_added.setdefault(name, []).append(fid)
        for name in sorted(set(old) - set(new)):
            report.extras_removed.setdefault(name, []).append(fid)
        for name in sorted(n for n in set(old) & set(new) if old[n] != new[n]):
            report.extras_changed.setdefault(name, []).append(fid)
    for fid in report.added_frames:
        if fb[fid].get("annotated"):
            report.label_changes.append(LabelChange(fid, 0, False, annotation_added=True))
    names_a, names_b = set(a.names), set(b.names)
    report.vocabulary_added = [n for n in b.names if n not in names_a]
    report.vocabulary_removed = [n for n in a.names if n not in names_b]
    report.vocabulary_renumbered = tuple(b.names[: len(a.names)]) != tuple(a.names) and not report.vocabulary_removed
    for set_name in sorted(set(a.splits) | set(b.splits)):
        pa, pb = a.splits.get(set_name, {}), b.splits.get(set_name, {})
        for part in sorted(set(pa) | set(pb)):
            ia, ib = set(pa.get(part, [])), set(pb.get(part, []))
            if ia != ib:
                report.split_changes.setdefault(set_name, {})[part] = {
                    "added": sorted(ib - ia), "removed": sorted(ia - ib)}
    report.camera_changed = a.manifest["camera"] != b.manifest["camera"]
    return report


def _label_change(a: DatasetVersion, b: DatasetVersion, fid: str) -> LabelChange | None:
    ann_a, ann_b = a.read_annotation(fid), b.read_annotation(fid)
    if ann_a is None and ann_b is None:
        return None
    if ann_a is None or ann_b is None:
        return LabelChange(fid, 0, True, annotation_added=ann_a is None, annotation_removed=ann_b is None)
    # compare by class *name*, so a renumbered vocabulary is not a label change
    names_a = np.array(("",) + ann_a.names, dtype=object)[ann_a.labels]
    names_b = np.array(("",) + ann_b.names, dtype=object)[ann_b.labels]
    changed = (names_a != names_b) | (ann_a.instances != ann_b.instances)
    support_a = {(r.supported, r.supporter, r.type) for r in ann_a.support}
    support_b = {(r.supported, r.supporter, r.type) for r in ann_b.support}
    pixels = int(changed.sum())
    if pixels == 0 and support_a == support_b:
        return None
    return LabelChange(fid, pixels, support_a != support_b)
