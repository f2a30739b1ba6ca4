"""Train/test splits of a dataset version: deterministic by seed, checked for scene leakage.

A dataset version stores a dict of named *split sets*; each split set maps part names to frame
ids (``{"default": {"train": [...], "test": [...]}, "random_00": {...}}``). This module makes
them from a split configuration and checks them:

- ``random``: frames (or whole scenes, ``by="scene"``) shuffled with the seed and cut at the
  train fraction. NYU Depth V1's protocol is ten random splits of about 60 % train / 40 % test
  (thesis section 4.6); ``count=10`` produces ``random_00`` .. ``random_09``.
- ``scene-disjoint``: whole scenes are assigned to parts so that no scene is in two parts and
  the frame counts come as close as possible to the requested fractions. The NYU Depth V2
  standard split (795 train / 654 test, section 3.2.3) is scene-disjoint.
  With ``"cover": "nyu13"`` (or ``"nyu40"``, ``"structure"``) the split also *covers the
  classes*: before the size rule, the smallest part (test) and then the others get, rarest class
  first, one unassigned scene for each class they do not show yet, so the test part shows every
  class and per-class scores are defined. The demo preset's ``default`` split is built so
  (``nyud reproduce --preset demo``).
- ``thirds``: train/val/test of equal size (the random train/val/test split of section 5.9.3),
  by scene unless ``by="frame"``.
- ``index-lists``: 1-based index lists into the dataset's frame order, e.g. the real
  ``splits.mat`` of NYU V2 (``trainNdxs``/``testNdxs``), reproduced exactly.

Every split set is checked: parts are disjoint, ids exist, and no scene appears in two parts
unless ``allow_scene_overlap`` (frame-level random splits leak scenes by construction, so they
need it explicitly).

The configuration is JSON (or the equivalent dict)::

    {"seed": 0, "allow_scene_overlap": false,
     "sets": [{"name": "default", "kind": "scene-disjoint", "train": 0.6},
              {"name": "random", "kind": "random", "count": 10, "train": 0.6, "by": "scene"},
              {"name": "thirds", "kind": "thirds"},
              {"name": "nyuv2", "kind": "index-lists", "path": "splits.mat"}]}

A file holding already-made splits (``{"splits": {...}}``, as ``nyud split -o`` writes) is
accepted wherever a configuration is.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nyud.errors import InputFormatError, ValidationError

#: a split set: part name -> frame ids
SplitSet = dict[str, list[str]]
#: all split sets of a dataset version
Splits = dict[str, SplitSet]

KINDS = ("random", "scene-disjoint", "thirds", "index-lists")


# -- seeding --------------------------------------------------------------------------------

def _rng(seed: int, name: str) -> np.random.Generator:
    """A generator that depends on the seed *and* the split set's name.

    Two split sets with the same seed but different names (``random_00``, ``random_01``) get
    independent permutations; the digest makes this stable across Python runs (``hash()`` is
    salted per process).
    """
    digest = hashlib.sha256(f"{int(seed)}:{name}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def _sorted_unique(ids: Sequence[str], what: str = "frame ids") -> list[str]:
    out = sorted(set(ids))
    if len(out) != len(ids):
        seen: set[str] = set()
        dup = next(i for i in ids if i in seen or seen.add(i))  # type: ignore[func-returns-value]
        raise ValidationError(f"duplicate entry in {what}", frame=dup, field=what,
                              expected="unique ids", got="duplicate")
    return out


# -- the split makers (pure) --------------------------------------------------------------------

def part_sizes(n: int, fractions: Sequence[float]) -> list[int]:
    """Integer part sizes summing to ``n`` that follow ``fractions`` (largest remainder).

    ``part_sizes(10, [0.6, 0.4]) == [6, 4]``; ``part_sizes(10, [1/3]*3) == [4, 3, 3]``.
    """
    fr = np.asarray(fractions, dtype=np.float64)
    if fr.ndim != 1 or fr.size == 0 or np.any(fr < 0) or fr.sum() <= 0:
        raise ValidationError("split fractions must be non-negative and not all zero",
                              field="fractions", expected="e.g. [0.6, 0.4]", got=list(fractions))
    exact = fr / fr.sum() * n
    sizes = np.floor(exact).astype(int)
    # hand the remaining frames to the largest remainders; ties go to the earlier part
    order = np.argsort(-(exact - sizes), kind="stable")
    sizes[order[: n - int(sizes.sum())]] += 1
    return [int(s) for s in sizes]


def random_split(frame_ids: Sequence[str], *, train: float = 0.6, seed: int = 0,
                 name: str = "random", parts: Sequence[str] = ("train", "test"),
                 fractions: Sequence[float] | None = None) -> SplitSet:
    """Shuffle the frames with the seed and cut them into parts (frame level; may leak scenes).

    ``fractions`` defaults to ``(train, 1 - train)`` for two parts.
    """
    ids = _sorted_unique(frame_ids)
    fractions = _fractions(parts, train, fractions)
    order = _rng(seed, name).permutation(len(ids))
    sizes = part_sizes(len(ids), fractions)
    out: SplitSet = {}
    start = 0
    for part, size in zip(parts, sizes):
        out[part] = sorted(ids[i] for i in order[start:start + size])
        start += size
    return out


def scene_disjoint_split(scene_of: Mapping[str, str], *, train: float = 0.6, seed: int = 0,
                         name: str = "scene-disjoint", parts: Sequence[str] = ("train", "test"),
                         fractions: Sequence[float] | None = None,
                         classes_of: Mapping[str, Iterable[int]] | None = None) -> SplitSet:
    """Assign whole scenes to parts, frame counts as close as possible to ``fractions``.

    Scenes are visited in a seeded random order; each goes to the part whose frame count is
    furthest below its target ``fraction * N`` (relative deficit ``(target - count) / target``),
    so small and large scenes mix and no part stays empty while scenes remain. No scene is in
    two parts by construction.

    With ``classes_of`` the parts first *cover the classes*: part by part, smallest target first,
    for each class in order of the number of scenes showing it (fewest first; ties by class) that
    the part shows no scene of yet, the part gets the first unassigned scene (in the seeded order)
    showing it. So the smallest part (the test part of a 60/40 split) shows every class the data
    shows, and per-class scores are defined; the other parts show every class some scene left
    for them shows (a class of a single scene is only in the test part). The remaining scenes
    then follow the deficit rule above.

    Parameters
    ----------
    scene_of
        Frame id -> scene id.
    classes_of
        Frame id -> the classes its labels show (0, unlabelled, is ignored).
    """
    fractions = _fractions(parts, train, fractions)
    by_scene: dict[str, list[str]] = {}
    for frame_id in sorted(scene_of):
        by_scene.setdefault(scene_of[frame_id], []).append(frame_id)
    scenes = sorted(by_scene)
    if len(scenes) < sum(1 for f in fractions if f > 0):
        raise ValidationError("too few scenes for a scene-disjoint split", field="scenes",
                              expected=f">= {sum(1 for f in fractions if f > 0)} scenes",
                              got=len(scenes))
    total = len(scene_of)
    targets = np.asarray(fractions, dtype=np.float64) / float(np.sum(fractions)) * total
    counts = np.zeros(len(parts))
    assigned: list[list[str]] = [[] for _ in parts]
    order = [scenes[k] for k in _rng(seed, name).permutation(len(scenes))]
    if classes_of is not None:
        shows: dict[str, set[int]] = {sc: set() for sc in scenes}
        for frame_id, classes in classes_of.items():
            if frame_id in scene_of:
                shows[scene_of[frame_id]].update(int(c) for c in classes if int(c) != 0)
        part_classes: list[set[int]] = [set() for _ in parts]
        by_size = sorted((p for p in range(len(parts)) if targets[p] > 0), key=lambda p: (targets[p], p))
        all_classes = set().union(*shows.values())
        rarest_first = sorted(all_classes, key=lambda c: (sum(c in shows[sc] for sc in scenes), c))
        for part in by_size:
            for cls in rarest_first:
                if cls in part_classes[part]:
                    continue
                scene = next((sc for sc in order if cls in shows[sc]), None)
                if scene is None:
                    continue
                order.remove(scene)
                assigned[part].extend(by_scene[scene])
                counts[part] += len(by_scene[scene])
                part_classes[part] |= shows[scene]
    for scene in order:
        with np.errstate(divide="ignore", invalid="ignore"):
            deficit = np.where(targets > 0, (targets - counts) / targets, -np.inf)
        part = int(np.argmax(deficit))  # first part wins a tie: deterministic
        assigned[part].extend(by_scene[scene])
        counts[part] += len(by_scene[scene])
    return {p: sorted(a) for p, a in zip(parts, assigned)}


def index_list_split(frame_order: Sequence[str], lists: Mapping[str, Sequence[int]]) -> SplitSet:
    """Parts given as 1-based indices into ``frame_order`` (MATLAB ``splits.mat`` convention).

    ``index_list_split(ids, {"train": trainNdxs, "test": testNdxs})`` reproduces the NYU V2
    standard split exactly when ``ids`` is the labelled frames in the file's order.
    """
    n = len(frame_order)
    out: SplitSet = {}
    for part, indices in lists.items():
        idx = np.asarray(indices, dtype=np.int64).ravel()
        bad = idx[(idx < 1) | (idx > n)]
        if bad.size:
            raise ValidationError("split index outside the dataset's frames", field=part,
                                  expected=f"1..{n} (1-based)", got=int(bad[0]))
        if np.unique(idx).size != idx.size:
            raise ValidationError("split index repeated within a part", field=part,
                                  expected="unique indices", got="duplicates")
        out[part] = [frame_order[i - 1] for i in idx]
    return out


def split_to_index_lists(split: Mapping[str, Sequence[str]],
                         frame_order: Sequence[str]) -> dict[str, np.ndarray]:
    """Inverse of :func:`index_list_split`: 1-based ``uint16`` ``(n, 1)`` columns per part.

    This is the layout of NYU's ``splits.mat`` (``trainNdxs`` uint16 (795, 1)). Indices are
    sorted ascending, as in the real file.
    """
    position = {fid: i + 1 for i, fid in enumerate(frame_order)}
    dtype = np.uint16 if len(frame_order) <= 65535 else np.uint32
    out = {}
    for part, ids in split.items():
        missing = [f for f in ids if f not in position]
        if missing:
            raise ValidationError("split refers to a frame that is not in the dataset",
                                  frame=missing[0], field=part)
        out[part] = np.sort(np.array([position[f] for f in ids], dtype=dtype)).reshape(-1, 1)
    return out


def _fractions(parts: Sequence[str], train: float,
               fractions: Sequence[float] | None) -> list[float]:
    if fractions is None:
        if len(parts) != 2:
            raise ValidationError("give fractions for splits with more than two parts",
                                  field="fractions", expected=f"{len(parts)} numbers", got=None)
        if not 0.0 < float(train) < 1.0:
            raise ValidationError("train fraction must be strictly between 0 and 1",
                                  field="train", expected="0 < train < 1", got=train)
        return [float(train), 1.0 - float(train)]
    if len(fractions) != len(parts):
        raise ValidationError("one fraction per part", field="fractions",
                              expected=len(parts), got=len(fractions))
    return [float(f) for f in fractions]


# -- checks -----------------------------------------------------------------------------------

@dataclass
class SplitProblem:
    split_set: str
    message: str


def scene_overlap(split: Mapping[str, Sequence[str]], scene_of: Mapping[str, str]) -> dict[str, list[str]]:
    """Scenes that appear in more than one part: scene id -> the parts it is in (sorted)."""
    parts_of: dict[str, set[str]] = {}
    for part, ids in split.items():
        for fid in ids:
            parts_of.setdefault(scene_of.get(fid, ""), set()).add(part)
    return {s: sorted(p) for s, p in sorted(parts_of.items()) if len(p) > 1}


def validate_splits(splits: Mapping[str, Mapping[str, Sequence[str]]], scene_of: Mapping[str, str],
                    *, allow_scene_overlap: bool = False) -> None:
    """Refuse split sets that are malformed or leak a scene across parts.

    Checks per split set: at least one part, every id is a frame of the dataset, no frame in two
    parts, and (unless ``allow_scene_overlap``) no scene in two parts.

    Raises
    ------
    ValidationError
        Naming the split set, the part and the offending frame or scene.
    """
    if not isinstance(splits, Mapping):
        raise ValidationError("splits must map split-set names to parts", field="splits",
                              expected="dict", got=type(splits).__name__)
    for set_name, split in splits.items():
        if not isinstance(split, Mapping) or not split:
            raise ValidationError("a split set maps part names to frame-id lists",
                                  field=f"splits.{set_name}", expected="{'train': [...], ...}",
                                  got=split)
        owner: dict[str, str] = {}
        for part, ids in split.items():
            if isinstance(ids, str | bytes) or not isinstance(ids, Sequence):
                raise ValidationError("a part is a list of frame ids",
                                      field=f"splits.{set_name}.{part}", expected="list",
                                      got=type(ids).__name__)
            for fid in ids:
                if fid not in scene_of:
                    raise ValidationError("split refers to a frame that is not in the dataset",
                                          frame=str(fid), field=f"splits.{set_name}.{part}")
                if fid in owner:
                    raise ValidationError("frame is in two parts of one split set", frame=fid,
                                          field=f"splits.{set_name}",
                                          expected="disjoint parts",
                                          got=f"in '{owner[fid]}' and '{part}'")
                owner[fid] = part
        if not allow_scene_overlap:
            leaks = scene_overlap(split, scene_of)
            if leaks:
                scene, parts = next(iter(leaks.items()))
                raise ValidationError(
                    f"split set '{set_name}' puts scene '{scene}' in parts {parts} "
                    f"({len(leaks)} scene(s) leak in all); use a scene-disjoint split or pass "
                    "--allow-scene-overlap", field=f"splits.{set_name}",
                    expected="no scene in two parts", got=f"{len(leaks)} leaking scene(s)")


# -- configuration ----------------------------------------------------------------------------

@dataclass(frozen=True)
class SplitSpec:
    """One entry of a split configuration (see the module docstring)."""

    name: str
    kind: str
    train: float = 0.6
    count: int = 1
    by: str = "frame"
    parts: tuple[str, ...] = ("train", "test")
    fractions: tuple[float, ...] | None = None
    path: str | None = None
    seed: int | None = None
    #: class set the parts must cover (scene-disjoint only): "nyu13", "nyu40", "structure"
    cover: str | None = None


#: class sets a scene-disjoint split can cover
COVER_CLASS_SETS = ("nyu13", "nyu40", "structure")


@dataclass
class SplitConfig:
    """A parsed split configuration."""

    seed: int = 0
    allow_scene_overlap: bool = False
    sets: list[SplitSpec] = field(default_factory=list)
    #: ready-made splits (from a ``nyud split -o`` file), used as they are
    fixed: Splits | None = None

    def to_dict(self) -> dict:
        """Canonical JSON-able form, recorded in the dataset's build config."""
        if self.fixed is not None:
            return {"allow_scene_overlap": self.allow_scene_overlap, "splits": self.fixed}
        sets = []
        for s in self.sets:
            d = {"name": s.name, "kind": s.kind}
            if s.kind != "index-lists":
                d.update(train=s.train, by=s.by, parts=list(s.parts))
                if s.fractions is not None:
                    d["fractions"] = list(s.fractions)
                if s.count != 1:
                    d["count"] = s.count
                if s.seed is not None:
                    d["seed"] = s.seed
                if s.cover is not None:
                    d["cover"] = s.cover
            else:
                d["path"] = s.path
                d["parts"] = list(s.parts)
            sets.append(d)
        return {"seed": self.seed, "allow_scene_overlap": self.allow_scene_overlap, "sets": sets}


#: the configuration used when a build names none
DEFAULT_CONFIG = {"seed": 0, "sets": [{"name": "default", "kind": "scene-disjoint", "train": 0.6}]}

#: named presets usable instead of a file (``--splits nyu-v1``)
PRESETS: dict[str, dict] = {
    "default": DEFAULT_CONFIG,
    "scene-disjoint": DEFAULT_CONFIG,
    "nyu-v1": {"seed": 0, "allow_scene_overlap": True,
               "sets": [{"name": "default", "kind": "scene-disjoint", "train": 0.6},
                        {"name": "random", "kind": "random", "count": 10, "train": 0.6}]},
    "thirds": {"seed": 0, "sets": [{"name": "default", "kind": "scene-disjoint", "train": 0.6},
                                   {"name": "thirds", "kind": "thirds"}]},
}


def parse_config(data: Mapping | None, *, path: str | Path | None = None) -> SplitConfig:
    """Check and parse a split configuration dict (``None`` = :data:`DEFAULT_CONFIG`)."""
    if data is None:
        data = DEFAULT_CONFIG
    if not isinstance(data, Mapping):
        raise InputFormatError("split configuration must be a JSON object", path=path,
                               expected="object", got=type(data).__name__)
    base = Path(path).parent if path else Path(".")
    allow = bool(data.get("allow_scene_overlap", False))
    if "splits" in data:
        fixed = data["splits"]
        if not isinstance(fixed, Mapping):
            raise InputFormatError("'splits' must map split-set names to parts", path=path,
                                   field="splits")
        return SplitConfig(allow_scene_overlap=allow, fixed=_parse_fixed(fixed, path))
    seed = data.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise InputFormatError("seed must be an integer", path=path, field="seed",
                               expected="int", got=seed)
    raw_sets = data.get("sets")
    if not isinstance(raw_sets, list) or not raw_sets:
        raise InputFormatError("split configuration needs a non-empty 'sets' list", path=path,
                               field="sets", expected="list of split specs", got=raw_sets)
    specs = []
    names: set[str] = set()
    for i, raw in enumerate(raw_sets):
        where = f"sets[{i}]"
        if not isinstance(raw, Mapping):
            raise InputFormatError("a split spec is an object", path=path, field=where)
        kind = raw.get("kind")
        if kind not in KINDS:
            raise InputFormatError("unknown split kind", path=path, field=f"{where}.kind",
                                   expected=" | ".join(KINDS), got=kind)
        name = raw.get("name", "default" if i == 0 else kind)
        if not isinstance(name, str) or not name:
            raise InputFormatError("split name must be a non-empty string", path=path,
                                   field=f"{where}.name", got=name)
        default_by = "scene" if kind in ("scene-disjoint", "thirds") else "frame"
        default_parts = ("train", "val", "test") if kind == "thirds" else ("train", "test")
        parts = raw.get("parts", default_parts)
        if (not isinstance(parts, (list, tuple)) or not parts
                or not all(isinstance(p, str) and p for p in parts)):
            raise InputFormatError("parts must be a non-empty list of part names", path=path,
                                   field=f"{where}.parts", expected="list of strings", got=parts)
        parts = tuple(parts)
        fractions = raw.get("fractions")
        if fractions is not None and (
                not isinstance(fractions, (list, tuple))
                or not all(isinstance(f, (int, float)) and not isinstance(f, bool)
                           for f in fractions)):
            raise InputFormatError("fractions must be a list of numbers", path=path,
                                   field=f"{where}.fractions", expected="list of numbers",
                                   got=fractions)
        set_seed = raw.get("seed")
        if set_seed is not None and (not isinstance(set_seed, int) or isinstance(set_seed, bool)):
            raise InputFormatError("seed must be an integer", path=path, field=f"{where}.seed",
                                   expected="int", got=set_seed)
        if kind == "thirds" and fractions is None:
            fractions = [1.0] * len(parts)
        count = raw.get("count", 1)
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise InputFormatError("count must be a positive integer", path=path,
                                   field=f"{where}.count", got=count)
        by = raw.get("by", default_by)
        if by not in ("frame", "scene"):
            raise InputFormatError("'by' must be 'frame' or 'scene'", path=path,
                                   field=f"{where}.by", got=by)
        if kind == "scene-disjoint" and by != "scene":
            raise InputFormatError("a scene-disjoint split is by scene", path=path,
                                   field=f"{where}.by", expected="scene", got=by)
        spec_path = raw.get("path")
        if kind == "index-lists":
            if not spec_path:
                raise InputFormatError("an index-lists split needs 'path' (e.g. splits.mat)",
                                       path=path, field=f"{where}.path")
            spec_path = str((base / spec_path) if not Path(spec_path).is_absolute() else spec_path)
        try:
            train = float(raw.get("train", 0.6))
        except (TypeError, ValueError):
            raise InputFormatError("train must be a number", path=path, field=f"{where}.train",
                                   got=raw.get("train")) from None
        cover = raw.get("cover")
        if cover is not None and (kind != "scene-disjoint" or cover not in COVER_CLASS_SETS):
            raise InputFormatError("'cover' names the class set a scene-disjoint split covers",
                                   path=path, field=f"{where}.cover",
                                   expected=" | ".join(COVER_CLASS_SETS) + " (scene-disjoint only)",
                                   got=cover if kind == "scene-disjoint" else f"{cover} on a {kind} split")
        spec = SplitSpec(name=name, kind=kind, train=train, count=count, by=by, parts=parts,
                         fractions=tuple(float(f) for f in fractions) if fractions else None,
                         path=spec_path, seed=set_seed, cover=cover)
        produced = _set_names(spec)
        clash = names.intersection(produced)
        if clash:
            raise InputFormatError("two split sets share a name", path=path, field=where,
                                   got=sorted(clash)[0])
        names.update(produced)
        specs.append(spec)
    return SplitConfig(seed=seed, allow_scene_overlap=allow, sets=specs)


def _parse_fixed(fixed: Mapping, path: str | Path | None) -> dict[str, dict[str, list[str]]]:
    """Check fixed split sets: ``{set name: {part: [frame id, ...]}}``."""
    out: dict[str, dict[str, list[str]]] = {}
    for name, split in fixed.items():
        where = f"splits.{name}"
        if not isinstance(split, Mapping):
            raise InputFormatError("a fixed split set maps part names to lists of frame ids",
                                   path=path, field=where, expected="object",
                                   got=type(split).__name__)
        parts: dict[str, list[str]] = {}
        for part, ids in split.items():
            if (not isinstance(ids, (list, tuple))
                    or not all(isinstance(f, str) for f in ids)):
                raise InputFormatError("a part is a list of frame ids", path=path,
                                       field=f"{where}.{part}", expected="list of strings",
                                       got=ids if not isinstance(ids, (list, tuple))
                                       else type(ids).__name__)
            parts[str(part)] = list(ids)
        out[str(name)] = parts
    return out


def load_config(spec: str | Path | None) -> SplitConfig:
    """A configuration from a JSON file, a preset name (:data:`PRESETS`) or ``None`` (default)."""
    if spec is None:
        return parse_config(None)
    if str(spec) in PRESETS and not Path(spec).exists():
        return parse_config(PRESETS[str(spec)])
    p = Path(spec)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise InputFormatError("split configuration not found (a JSON file or one of "
                               f"{', '.join(sorted(PRESETS))})", path=p) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputFormatError(f"not valid JSON ({exc.msg} at line {exc.lineno})", path=p) from None
    except RecursionError:
        raise InputFormatError("not valid JSON (nested too deeply)", path=p) from None
    return parse_config(data, path=p)


def _set_names(spec: SplitSpec) -> list[str]:
    if spec.count == 1:
        return [spec.name]
    width = max(2, len(str(spec.count - 1)))
    return [f"{spec.name}_{k:0{width}d}" for k in range(spec.count)]


def read_index_lists(path: str | Path, parts: Sequence[str] = ("train", "test")) -> dict[str, np.ndarray]:
    """Read ``<part>Ndxs`` variables (1-based) from a MATLAB ``splits.mat``.

    Raises
    ------
    InputFormatError
        If the file is missing, not a MAT-file, or lacks a ``<part>Ndxs`` variable.
    """
    import scipy.io

    path = Path(path)
    try:
        mat = scipy.io.loadmat(path)
    except FileNotFoundError:
        raise InputFormatError("split index file not found", path=path) from None
    except Exception as exc:  # scipy raises ValueError/TypeError/MatReadError on junk
        raise InputFormatError(f"not a readable MATLAB file ({exc})", path=path) from None
    out = {}
    for part in parts:
        key = f"{part}Ndxs"
        if key not in mat:
            raise InputFormatError("split index variable missing", path=path, field=key,
                                   expected=key, got=sorted(k for k in mat if not k.startswith("__")))
        out[part] = np.asarray(mat[key]).ravel().astype(np.int64)
    return out


def make_splits(config: SplitConfig, frame_order: Sequence[str],
                scene_of: Mapping[str, str],
                classes_of: Callable[[str], Mapping[str, Iterable[int]]] | None = None) -> Splits:
    """Make every split set of ``config`` and validate them (:func:`validate_splits`).

    Parameters
    ----------
    frame_order
        The dataset's frames in their stored order (index lists refer to it).
    scene_of
        Frame id -> scene id, for every frame.
    classes_of
        Class set name -> (frame id -> the classes the frame shows); asked only for the class
        sets that split specs with ``cover`` name.
    """
    if config.fixed is not None:
        splits = {k: {p: list(v) for p, v in s.items()} for k, s in config.fixed.items()}
    else:
        splits = {}
        for spec in config.sets:
            seed = config.seed if spec.seed is None else int(spec.seed)
            covered = None
            if spec.cover is not None:
                if classes_of is None:
                    raise ValidationError(f"split set '{spec.name}' covers {spec.cover} classes but the "
                                          "frames' labels were not given", field=f"splits.{spec.name}.cover")
                covered = classes_of(spec.cover)
            for set_name in _set_names(spec):
                splits[set_name] = _make_one(spec, set_name, seed, frame_order, scene_of, covered)
    validate_splits(splits, scene_of, allow_scene_overlap=config.allow_scene_overlap)
    return splits


def _make_one(spec: SplitSpec, set_name: str, seed: int, frame_order: Sequence[str],
              scene_of: Mapping[str, str], classes_of: Mapping[str, Iterable[int]] | None = None) -> SplitSet:
    kwargs = dict(train=spec.train, seed=seed, name=set_name, parts=spec.parts,
                  fractions=spec.fractions)
    if spec.kind == "index-lists":
        return index_list_split(frame_order, read_index_lists(spec.path, spec.parts))
    if spec.by == "scene":
        return scene_disjoint_split(scene_of, classes_of=classes_of, **kwargs)
    return random_split(list(frame_order), **kwargs)


def summarise(splits: Mapping[str, Mapping[str, Sequence[str]]],
              scene_of: Mapping[str, str]) -> list[dict]:
    """One row per split set and part: frames, scenes (for reports and ``nyud split``)."""
    rows = []
    for set_name, split in splits.items():
        for part, ids in split.items():
            rows.append({"split_set": set_name, "part": part, "frames": len(ids),
                         "scenes": len({scene_of.get(f, "") for f in ids})})
    return rows
