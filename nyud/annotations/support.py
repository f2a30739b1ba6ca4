"""Support relations: validation and the NYU ``support_labels.mat`` form, both ways, exactly.

Our records (:class:`nyud.records.SupportRelation`) key relations by the stable region identity
``(label, instance)``. NYU's released form (Silberman et al. ECCV 2012; thesis section 7.1;
nyu-formats.md sections 8 and 11) is, per image, an ``N x 3`` double array of rows
``[supported region, supporting region, type]`` where

- region ids number the regions of the **cropped** ``427 x 561`` image (``get_projection_mask``:
  rows 45..471, columns 41..601 in MATLAB, ``[44:471, 40:601]`` in NumPy) in instance-mask order
  (sorted by label, then instance) after dropping regions of fewer than
  ``MIN_PIXELS_PER_REGION = 10`` pixels and renumbering 1..R
  (:func:`nyud.regions.region_map` with ``min_pixels=10`` on the cropped maps);
- type 1 = supported from below, 2 = from behind; supporter ``-1`` = the hidden floor;
- every floor region gets a row ``[id, 0, 0]`` (``get_ground_truth_support_relns``).

:func:`to_nyu_rows` and :func:`from_nyu_rows` convert between the two; relations whose regions
do not survive the crop or the 10-pixel rule cannot be written and are returned separately.
Floor rows are derived from the labels (a region is floor when its class's structure class is
1, :func:`nyud.annotations.vocab.structure_class`), so they are not stored in our records; they
are written after the relations, in region order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nyud.annotations import vocab
from nyud.errors import InputFormatError, ValidationError
from nyud.records import Annotation, RegionKey, SupportRelation, SupportType
from nyud.regions import NYU_MIN_PIXELS_PER_REGION, region_keys, region_map

#: NYU V2 image size and the ECCV12 projection-mask crop (nyu-formats.md section 5)
NYU_IMAGE_SHAPE = (480, 640)
NYU_CROP = (slice(44, 471), slice(40, 601))
NYU_CROPPED_SHAPE = (427, 561)
HIDDEN_FLOOR_ID = -1


@dataclass(frozen=True)
class SupportIssue:
    """One problem of a frame's support relations.

    ``relation`` is the index of the offending relation in ``Annotation.support`` (None for
    problems of a region, e.g. a cycle or a floor row).
    """

    message: str
    where: str
    relation: int | None = None

    def __str__(self) -> str:
        return f"{self.where}: {self.message}"


def describe(key: RegionKey | None, names: Sequence[str]) -> str:
    """``'cup 2 (label 42, instance 2)'``, or ``'hidden floor'`` for ``None``."""
    if key is None:
        return "hidden floor"
    name = names[key.label - 1] if 0 < key.label <= len(names) else f"label {key.label}"
    return f"{name} {key.instance} (label {key.label}, instance {key.instance})"


def floor_labels(names: Sequence[str]) -> set[int]:
    """Labels whose class is floor/ground (structure class 1); unknown names are not floor."""
    out = set()
    for k, name in enumerate(names, start=1):
        record = vocab.lookup(name)
        if record is not None and record.structure == vocab.FLOOR:
            out.add(k)
    return out


def validate_support(annotation: Annotation, floor: set[int] | None = None) -> list[SupportIssue]:
    """Every problem of a frame's relations (empty list = valid).

    Checks (thesis section 7.2: every region is supported by a visible region, by the hidden
    floor, or is the ground itself): both regions exist in the instance map; no region supports
    itself; the type is 1 or 2; floor regions need no support (a floor region that is
    supported is a problem); no support cycles; no duplicate relations.
    """
    names = annotation.names
    floor = floor_labels(names) if floor is None else floor
    present = set(region_keys(annotation.labels, annotation.instances))
    issues: list[SupportIssue] = []
    seen: dict[tuple, int] = {}
    edges: dict[RegionKey, list[tuple[RegionKey, int]]] = {}
    for k, rel in enumerate(annotation.support):
        where = f"relation {k} ({describe(rel.supported, names)} <- {describe(rel.supporter, names)})"
        ok = True
        for role, key in (("supported", rel.supported), ("supporter", rel.supporter)):
            if key is not None and key not in present:
                issues.append(SupportIssue(f"{role} region {describe(key, names)} is not in the "
                                           "instance map", where, k))
                ok = False
        if rel.supporter == rel.supported:
            issues.append(SupportIssue("a region cannot support itself", where, k))
            ok = False
        if int(rel.type) not in (SupportType.FROM_BELOW, SupportType.FROM_BEHIND):
            issues.append(SupportIssue(f"type must be 1 or 2, got {int(rel.type)}", where, k))
            ok = False
        if rel.supported.label in floor:
            issues.append(SupportIssue("floor regions need no support", where, k))
            ok = False
        ident = (rel.supported, rel.supporter, int(rel.type))
        if ident in seen:
            issues.append(SupportIssue(f"duplicate of relation {seen[ident]}", where, k))
            ok = False
        seen.setdefault(ident, k)
        if ok and rel.supporter is not None:
            edges.setdefault(rel.supported, []).append((rel.supporter, k))
    for cycle in find_cycles(edges):
        chain = " -> ".join(describe(key, names) for key, _ in cycle)
        issues.append(SupportIssue(f"support cycle: {chain} -> {describe(cycle[0][0], names)}",
                                   f"relations {', '.join(str(k) for _, k in cycle)}",
                                   cycle[-1][1]))
    return issues


def find_cycles(edges: dict[RegionKey, list[tuple[RegionKey, int]]]) -> list[list[tuple[RegionKey, int]]]:
    """Cycles of the "is supported by" graph, each as ``[(region, relation index), ...]``.

    Iterative depth-first search with white/grey/black colouring; a grey successor closes a
    cycle. Each cycle is reported once (from where the search first meets it).
    """
    state: dict[RegionKey, int] = {}  # 1 = on the stack, 2 = done
    cycles = []
    for start in sorted(edges):
        if state.get(start):
            continue
        stack = [(start, iter(edges.get(start, ())))]
        path: list[tuple[RegionKey, int]] = []
        state[start] = 1
        while stack:
            node, successors = stack[-1]
            step = next(successors, None)
            if step is None:
                state[node] = 2
                stack.pop()
                if path:
                    path.pop()
                continue
            succ, rel = step
            if state.get(succ) == 1:
                nodes = [n for n, _ in stack]
                first = nodes.index(succ)
                cycle = [(nodes[i], path[i][1]) for i in range(first, len(path))] + [(node, rel)]
                cycles.append(cycle)
            elif not state.get(succ):
                state[succ] = 1
                path.append((succ, rel))
                stack.append((succ, iter(edges.get(succ, ()))))
    return cycles


# ----------------------------------------------------------------------------- NYU numbering


def crop_to_nyu(array: np.ndarray) -> np.ndarray:
    """The ECCV12 ``crop_image``: ``array[44:471, 40:601]`` of a 480 x 640 image."""
    if array.shape[:2] != NYU_IMAGE_SHAPE:
        raise ValidationError("the NYU support numbering is defined on 480x640 images (cropped to "
                              "427x561); pass crop=False for other sizes", field="labels",
                              expected=NYU_IMAGE_SHAPE, got=array.shape[:2])
    return array[NYU_CROP]


def nyu_regions(labels: np.ndarray, instances: np.ndarray, crop: bool = True,
                min_pixels: int = NYU_MIN_PIXELS_PER_REGION) -> tuple[np.ndarray, list[RegionKey]]:
    """NYU support region numbering: ``region_map`` of the cropped maps, < 10 px dropped."""
    if crop:
        labels, instances = crop_to_nyu(labels), crop_to_nyu(instances)
    return region_map(labels, instances, min_pixels=min_pixels)


def to_nyu_rows(annotation: Annotation, crop: bool = True,
                min_pixels: int = NYU_MIN_PIXELS_PER_REGION,
                floor: set[int] | None = None) -> tuple[np.ndarray, list[SupportRelation]]:
    """Our relations -> NYU ``N x 3`` float64 rows ``[supported, supporter, type]``.

    Returns
    -------
    rows
        Relations in stored order, then ``[id, 0, 0]`` for every floor region in region order.
    dropped
        Relations that cannot be written because a region is cropped away or under
        ``min_pixels`` in the NYU numbering.
    """
    _, keys = nyu_regions(annotation.labels, annotation.instances, crop, min_pixels)
    ids = {key: k for k, key in enumerate(keys, start=1)}
    floor = floor_labels(annotation.names) if floor is None else floor
    rows, dropped = [], []
    for rel in annotation.support:
        supported = ids.get(rel.supported)
        supporter = HIDDEN_FLOOR_ID if rel.supporter is None else ids.get(rel.supporter)
        if supported is None or supporter is None:
            dropped.append(rel)
            continue
        rows.append((supported, supporter, int(rel.type)))
    rows += [(ids[key], 0, 0) for key in keys if key.label in floor]
    return np.array(rows, dtype=np.float64).reshape(-1, 3), dropped


def from_nyu_rows(rows: np.ndarray, labels: np.ndarray, instances: np.ndarray, crop: bool = True,
                  min_pixels: int = NYU_MIN_PIXELS_PER_REGION, *, frame: str | None = None,
                  names: Sequence[str] | None = None) -> tuple[SupportRelation, ...]:
    """NYU rows -> our relations (floor rows ``[id 0 0]`` are implied by the labels and skipped).

    Raises
    ------
    InputFormatError
        Naming the frame and row, for a row that is not 3 integers, a region id outside 1..R,
        a type other than 1/2 (or 0 in a floor row), a floor row of a non-floor region.
    """
    rows = np.asarray(rows, dtype=np.float64)
    if rows.size == 0:
        return ()
    if rows.ndim != 2 or rows.shape[1] != 3:
        raise InputFormatError("support labels must be N x 3 [supported, supporter, type]",
                               frame=frame, field="supportLabels", expected="(N, 3)", got=rows.shape)
    if not np.all(np.isfinite(rows)) or not np.all(rows == np.round(rows)):
        raise InputFormatError("support labels must be integers", frame=frame,
                               field="supportLabels", expected="integer values", got="fractions/NaN")
    _, keys = nyu_regions(labels, instances, crop, min_pixels)
    floor = floor_labels(names) if names is not None else None
    count = len(keys)
    relations = []
    for r, (supported, supporter, kind) in enumerate(rows.astype(np.int64)):
        where = f"row {r + 1} [{supported} {supporter} {kind}]"
        if not 1 <= supported <= count:
            raise InputFormatError(f"{where}: supported region id outside 1..{count}", frame=frame,
                                   field="supportLabels", expected=f"1..{count}", got=int(supported))
        if supporter == 0 and kind == 0:
            if floor is not None and keys[supported - 1].label not in floor:
                raise InputFormatError(f"{where}: floor row for a region that is not floor",
                                       frame=frame, field="supportLabels",
                                       expected="a floor-class region", got=str(keys[supported - 1]))
            continue
        if kind not in (1, 2):
            raise InputFormatError(f"{where}: support type must be 1 or 2", frame=frame,
                                   field="supportLabels", expected="1 or 2", got=int(kind))
        if supporter != HIDDEN_FLOOR_ID and not 1 <= supporter <= count:
            raise InputFormatError(f"{where}: supporting region id outside 1..{count} (or -1)",
                                   frame=frame, field="supportLabels", expected=f"-1 or 1..{count}",
                                   got=int(supporter))
        if supporter == supported:
            raise InputFormatError(f"{where}: a region cannot support itself", frame=frame,
                                   field="supportLabels", expected="two regions", got=int(supporter))
        relations.append(SupportRelation(keys[supported - 1],
                                         None if supporter == HIDDEN_FLOOR_ID else keys[supporter - 1],
                                         SupportType(int(kind))))
    return tuple(relations)


# ----------------------------------------------------------------------------- support_labels.mat


def write_support_mat(path: str | Path, rows_per_image: Sequence[np.ndarray]) -> None:
    """Write ``support_labels.mat``: variable ``supportLabels``, an ``n x 1`` cell of ``N x 3``
    double arrays (MATLAB v5, as the ECCV12 code loads it), atomically."""
    import io

    import scipy.io

    from nyud.io import atomic_write_bytes

    cell = np.empty((len(rows_per_image), 1), dtype=object)
    for k, rows in enumerate(rows_per_image):
        cell[k, 0] = np.asarray(rows, dtype=np.float64).reshape(-1, 3)
    buffer = io.BytesIO()
    scipy.io.savemat(buffer, {"supportLabels": cell}, do_compression=True)
    atomic_write_bytes(path, buffer.getvalue())


def read_support_mat(path: str | Path) -> list[np.ndarray]:
    """Read ``supportLabels`` of a ``support_labels.mat`` (v5 or v7.3) as a list of N x 3 arrays."""
    path = Path(path)
    if not path.is_file():
        raise InputFormatError("file not found", path=path)
    import h5py

    if h5py.is_hdf5(path):  # MATLAB v7.3
        return _read_support_h5(path)
    try:
        import scipy.io

        doc = scipy.io.loadmat(path)
        cell = doc.get("supportLabels")
        if cell is None:
            raise InputFormatError("no variable 'supportLabels'", path=path, field="supportLabels",
                                   expected="supportLabels", got=sorted(k for k in doc if not k.startswith("__")))
        return [np.asarray(item, dtype=np.float64).reshape(-1, 3) if np.size(item) else
                np.zeros((0, 3)) for item in cell.ravel()]
    except (ValueError, OSError, IndexError, TypeError) as exc:
        # scipy raises these (MatReadError is a ValueError) on truncated or foreign files
        raise InputFormatError(f"not a readable .mat file ({exc})", path=path) from None


def _read_support_h5(path: Path) -> list[np.ndarray]:
    import h5py

    with h5py.File(path, "r") as f:
        if "supportLabels" not in f:
            raise InputFormatError("no variable 'supportLabels'", path=path, field="supportLabels")
        refs = f["supportLabels"][()].ravel()
        out = []
        for i, ref in enumerate(refs):
            entry = f[ref]
            data = np.asarray(entry[()], dtype=np.float64)
            # MATLAB N x 3 is stored as 3 x N in HDF5; an empty [] as its dims vector (1-D, a
            # zero among the dims), flagged with the attribute MATLAB_empty
            if _is_h5_empty(entry, data):
                out.append(np.zeros((0, 3)))
            elif data.ndim == 2 and data.shape[0] == 3:
                out.append(data.T.reshape(-1, 3))
            else:
                raise InputFormatError(f"support cell entry {i + 1} (1-based) is not N x 3",
                                       path=path, field=f"supportLabels{{{i + 1}}}",
                                       expected="3 x N (MATLAB N x 3)", got=tuple(data.shape))
        return out


def _is_h5_empty(entry, data: np.ndarray) -> bool:
    """Whether a v7.3 cell entry is MATLAB's empty array (not an array of the wrong shape)."""
    if data.size == 0:
        return True
    if bool(np.asarray(entry.attrs.get("MATLAB_empty", 0)).any()):
        return True
    return data.ndim == 1 and np.issubdtype(entry.dtype, np.integer) and bool((data == 0).any())
