"""Segmentation trees from nested levels, their invariants, and their submission files.

One tree type everywhere: :class:`nyud.metrics.cub.SegmentationTree` (a parent array and a leaf
map). Builders return ``(tree, altitudes)`` as higra does; ``altitudes`` never decrease
rootwards, leaves have altitude 0. :func:`stages` turns altitudes into the merge stage of each
node (0 for leaves), what a ``tree`` submission stores.

Submission files of one frame (docs/submission-format.md, ``tree`` task):
``<scene_id>/<stem>.png`` (16-bit; value ``v >= 1`` = leaf node ``v - 1``, every pixel set) and
``<scene_id>/<stem>.tree.npz`` with ``parent`` (int, -1 for the single root) and ``stage``
(int, 0 for leaves, non-decreasing rootwards).
"""

from __future__ import annotations

import io

import numpy as np

from nyud.errors import ValidationError
from nyud.metrics.cub import SegmentationTree


def tree_from_levels(levels: list[np.ndarray], altitudes: list[float] | None = None, *,
                     add_root: bool = True) -> tuple[SegmentationTree, np.ndarray]:
    """Tree of nested partitions, finest first, and each node's altitude.

    Level ``k`` regions are nodes; a region's parent is the level-``k+1`` region holding it. A
    region equal to its parent (the parent's only child, same pixels) is one node, kept at the
    finest level where it appears (strict nesting, thesis section 5.1). ``altitudes[k]`` is the
    altitude of nodes first appearing at level ``k`` (default ``k``); leaves get 0. With
    ``add_root`` a whole-image root is added above the last level when it has several regions,
    at altitude ``altitudes[-1] + 1``.
    """
    if not levels:
        raise ValidationError("at least one level is needed", field="levels", expected=">= 1", got=0)
    shape = np.shape(levels[0])
    maps, counts = [], []
    for k, level in enumerate(levels):
        level = np.asarray(level)
        if level.shape != shape:
            raise ValidationError("levels differ in size", field=f"levels[{k}]", expected=shape, got=level.shape)
        _, inverse = np.unique(level.ravel(), return_inverse=True)
        maps.append(inverse.astype(np.int64))
        counts.append(int(inverse.max()) + 1 if inverse.size else 0)
    alt_of_level = list(range(len(levels))) if altitudes is None else [float(a) for a in altitudes]
    if len(alt_of_level) != len(levels):
        raise ValidationError("one altitude per level", field="altitudes", expected=len(levels),
                              got=len(alt_of_level))
    if add_root and counts[-1] > 1:
        maps.append(np.zeros(maps[0].size, np.int64))
        counts.append(1)
        alt_of_level.append(alt_of_level[-1] + 1.0)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    n = int(offsets[-1])
    parent = np.full(n, -1, np.int64)
    size = np.zeros(n, np.int64)
    level_of = np.zeros(n, np.int64)
    for k, m in enumerate(maps):
        size[offsets[k]:offsets[k + 1]] = np.bincount(m, minlength=counts[k])
        level_of[offsets[k]:offsets[k + 1]] = k
        if k + 1 < len(maps):
            pairs = np.unique(m * counts[k + 1] + maps[k + 1])
            child, up = pairs // counts[k + 1], pairs % counts[k + 1]
            if child.size != counts[k]:
                raise ValidationError("levels are not nested", field=f"levels[{k}]",
                                      expected="each region inside one coarser region",
                                      got="a region split between coarser regions")
            parent[offsets[k] + child] = offsets[k + 1] + up
    # a parent with one child of the same size is the same region: keep the child
    n_children = np.bincount(parent[parent >= 0], minlength=n)
    keep = np.ones(n, bool)
    for node in range(n):
        p = parent[node]
        if p >= 0 and n_children[p] == 1 and size[p] == size[node]:
            keep[p] = False
    # climb over dropped nodes
    up = parent.copy()
    for node in range(n - 1, -1, -1):
        p = up[node]
        if p >= 0 and not keep[p]:
            up[node] = up[p]
    new_index = np.cumsum(keep) - 1
    kept = np.flatnonzero(keep)
    new_parent = np.where(up[kept] >= 0, new_index[np.maximum(up[kept], 0)], -1)
    # the altitude of a kept node is that of the finest level it represents
    alt = np.array([alt_of_level[level_of[i]] for i in kept], dtype=np.float64)
    alt[level_of[kept] == 0] = 0.0
    leaf_map = new_index[offsets[0] + maps[0]].reshape(shape)
    return SegmentationTree(leaf_map, new_parent), alt


def stages(altitudes: np.ndarray, level_altitudes: np.ndarray | None = None) -> np.ndarray:
    """Merge stage of each node (0 = leaves).

    Integer altitudes (the greedy and biased trees number their levels) are the stages. Other
    altitudes (UCM thresholds) are placed among ``level_altitudes`` (the altitude of each level,
    finest first; default: the distinct altitudes present): stage ``k`` = the ``k``-th level, so a
    level that adds no node keeps its number.
    """
    alt = np.asarray(altitudes, np.float64)
    if level_altitudes is None:
        if np.all(alt == np.round(alt)):
            return alt.astype(np.int64)
        level_altitudes = np.unique(alt)
    levels = np.asarray(level_altitudes, np.float64)
    return np.searchsorted(levels, alt, side="left").astype(np.int64)


def check_tree(tree: SegmentationTree, stage: np.ndarray | None = None, *, single_root: bool = True) -> None:
    """Raise :class:`~nyud.errors.ValidationError` unless the tree is a valid segmentation tree.

    Checks (thesis section 5.1): completeness (every pixel on a leaf), a single root, strict
    nesting (every parent has more pixels than each child, hence at least two children or a
    larger region), and stage numbers non-decreasing rootwards with leaves at 0.
    """
    parent = tree.parent
    n = tree.num_nodes
    leaf_map = tree.leaf_map
    is_leaf = tree.is_leaf
    if leaf_map.size and np.any(~is_leaf[np.unique(leaf_map)]):
        raise ValidationError("leaf map uses inner nodes", field="leaf_map", expected="leaves", got="inner node")
    used = np.zeros(n, bool)
    used[np.unique(leaf_map)] = True
    if np.any(is_leaf & ~used):
        raise ValidationError("a leaf has no pixels", field="leaf_map", expected="every leaf used",
                              got=np.flatnonzero(is_leaf & ~used)[:10].tolist())
    roots = np.flatnonzero(parent < 0)
    if single_root and roots.size != 1:
        raise ValidationError("a tree needs a single root", field="parent", expected=1, got=int(roots.size))
    pixels = np.asarray(tree.ancestor_matrix() @ np.bincount(leaf_map.ravel(), minlength=n))
    child = np.flatnonzero(parent >= 0)
    if np.any(pixels[parent[child]] <= pixels[child]):
        raise ValidationError("nesting is not strict", field="parent", expected="parent larger than child",
                              got=child[pixels[parent[child]] <= pixels[child]][:10].tolist())
    if stage is not None:
        stage = np.asarray(stage)
        if stage.shape != (n,):
            raise ValidationError("one stage per node", field="stage", expected=(n,), got=stage.shape)
        if np.any(stage[is_leaf] != 0):
            raise ValidationError("leaves must have stage 0", field="stage", expected=0,
                                  got=np.unique(stage[is_leaf]).tolist())
        if np.any(stage[parent[child]] < stage[child]):
            raise ValidationError("stages decrease rootwards", field="stage", expected="non-decreasing",
                                  got=child[stage[parent[child]] < stage[child]][:10].tolist())


def truncate(tree: SegmentationTree, stage: np.ndarray, upto: int) -> SegmentationTree:
    """The forest of the nodes with ``stage <= upto`` (leaves keep their pixels)."""
    keep = np.asarray(stage) <= upto
    index = np.cumsum(keep) - 1
    parent = tree.parent[keep]
    parent = np.where((parent >= 0) & keep[np.maximum(parent, 0)], index[np.maximum(parent, 0)], -1)
    return SegmentationTree(index[tree.leaf_map], parent)


def leaf_png_values(tree: SegmentationTree) -> np.ndarray:
    """The 16-bit leaf image of a submission: ``leaf_map + 1``."""
    if tree.num_nodes >= 65535:
        raise ValidationError("too many nodes for a 16-bit leaf map", field="parent", expected="< 65535",
                              got=tree.num_nodes)
    return (tree.leaf_map + 1).astype(np.uint16)


def tree_npz_bytes(tree: SegmentationTree, stage: np.ndarray) -> bytes:
    """The ``.tree.npz`` member of a submission (``parent``, ``stage``), reproducible bytes."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, parent=tree.parent.astype(np.int32), stage=np.asarray(stage, np.int32))
    return buffer.getvalue()


def read_tree_files(png: np.ndarray, npz: dict, *, where: str = "tree") -> tuple[SegmentationTree, np.ndarray]:
    """A tree and its stages from a submission's leaf image and ``.tree.npz`` arrays."""
    for key in ("parent", "stage"):
        if key not in npz:
            raise ValidationError(f"{where}: the tree file has no {key!r}", field=key, expected="array", got=None)
    parent = np.asarray(npz["parent"]).astype(np.int64)
    stage = np.asarray(npz["stage"]).astype(np.int64)
    values = np.asarray(png).astype(np.int64)
    if values.size and values.min() < 1:
        raise ValidationError(f"{where}: leaf image has unassigned pixels (0)", field="png", expected=">= 1",
                              got=int(values.min()))
    tree = SegmentationTree(values - 1, parent)
    check_tree(tree, stage)
    return tree, stage
