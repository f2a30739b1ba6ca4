"""Features of every node of a segmentation tree: the f^reg, f^sem and f^pair of eqs. 5.3-5.5.

Tree nodes overlap (a node is the union of its leaves), so per-region feature code, which works
on planar region maps, runs once per *depth layer* (nodes of equal depth are disjoint) or per
*level* (the nodes alive at an altitude form a planar segmentation).

Generic region features f^reg (class-agnostic, :data:`REGION_COLUMNS`):

==================  =======================================================================
``bias``            1
``log_area``        log of the node's share of the image
``altitude``        the node's altitude (the UCM level where it appears; biased trees: level
                    index), divided by the tree's largest
``lifetime``        parent's altitude − own altitude (the root: 1 − own), same scale
``boundary_prob``   mean boundary probability on the node's boundary pixels
``interior_prob``   mean boundary probability on its other pixels
``is_leaf``         1 for leaves
``log_leaves``      log of the number of leaves below
==================  =======================================================================

Pairwise features f^pair on adjacent nodes that coexist in one level of the tree (both alive
at some altitude; the thesis's "all adjacent regions" of every level), :data:`PAIR_COLUMNS`:
``bias``, mean boundary probability along their shared boundary, log of its length (at the
finest level where both are alive).

Semantic features f^sem: chosen by the method — the 128-D non-SIFT Table 7.2 block
(:mod:`nyud.baselines.features.regions`, "RGBD features") with the bag of sparse-coded SIFT
(max-pooled over the node's keypoints) or with window CNN features
(:mod:`nyud.baselines.features.cnn`, masked windows of section 5.9.3; nodes whose window is
skipped, under 20×20 px, get zeros and a ``no_window`` flag).
"""

from __future__ import annotations

import numpy as np

from nyud.baselines.features.regions import N_STRUCTURE, structure_features
from nyud.baselines.features.sift import SiftCodebook, region_descriptors
from nyud.baselines.features.windows import WindowConfig, region_windows
from nyud.baselines.hierarchy.adjacency import region_adjacency
from nyud.baselines.inference.tree_cut import node_depths
from nyud.metrics.cub import SegmentationTree

REGION_COLUMNS = ("bias", "log_area", "altitude", "lifetime", "boundary_prob", "interior_prob",
                  "is_leaf", "log_leaves")
PAIR_COLUMNS = ("bias", "boundary_prob", "log_length")


def layer_maps(tree: SegmentationTree) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per depth: ``(map, nodes)`` — ``map`` is ``(H, W)`` with ``k + 1`` on the pixels of
    ``nodes[k]`` (0 elsewhere): nodes of one depth are disjoint."""
    depth = node_depths(tree.parent)
    # every leaf's ancestor at depth d (or -1 when the leaf is shallower)
    n = tree.num_nodes
    parent = tree.parent
    out = []
    leaf_ids = tree.leaf_map
    # each leaf's ancestor at every depth: walk up from each leaf once
    max_d = int(depth.max()) if n else 0
    table = np.full((n, max_d + 1), -1, dtype=np.int64)
    for leaf in tree.leaves:
        node = int(leaf)
        while node != -1:
            table[leaf, depth[node]] = node
            node = int(parent[node])
    for d in range(max_d + 1):
        nodes = np.flatnonzero(depth == d)
        lut = np.zeros(n + 1, dtype=np.int64)
        lut[nodes] = np.arange(1, nodes.size + 1)
        owner = table[:, d]
        pix = owner[leaf_ids]
        layer = np.where(pix >= 0, lut[np.maximum(pix, 0)], 0)
        out.append((layer, nodes))
    return out


def leaf_counts(tree: SegmentationTree) -> np.ndarray:
    counts = tree.is_leaf.astype(np.int64)
    depth = node_depths(tree.parent)
    for i in np.argsort(-depth, kind="stable"):
        p = tree.parent[i]
        if p >= 0:
            counts[p] += counts[i]
    return counts


def region_features(tree: SegmentationTree, altitudes: np.ndarray, prob: np.ndarray) -> np.ndarray:
    """``(R, 8)`` generic region features (module table)."""
    n = tree.num_nodes
    alt = np.asarray(altitudes, np.float64)
    top = max(float(alt.max()), 1e-9)
    parent_alt = np.where(tree.parent >= 0, alt[np.maximum(tree.parent, 0)], top * 1.0 + top / 10)
    out = np.zeros((n, len(REGION_COLUMNS)))
    out[:, 0] = 1.0
    out[:, 2] = alt / top
    out[:, 3] = (parent_alt - alt) / top
    out[:, 6] = tree.is_leaf
    out[:, 7] = np.log(leaf_counts(tree))
    flat_p = np.asarray(prob, np.float64).ravel()
    size = tree.leaf_map.size
    for layer, nodes in layer_maps(tree):
        lab = layer
        edge = np.zeros(lab.shape, bool)
        diff_h = lab[:, 1:] != lab[:, :-1]
        diff_v = lab[1:, :] != lab[:-1, :]
        edge[:, 1:] |= diff_h
        edge[:, :-1] |= diff_h
        edge[1:, :] |= diff_v
        edge[:-1, :] |= diff_v
        flat = lab.ravel()
        m = nodes.size + 1
        area = np.bincount(flat, minlength=m)[1:]
        e = edge.ravel()
        b_sum = np.bincount(flat[e], flat_p[e], minlength=m)[1:]
        b_cnt = np.bincount(flat[e], minlength=m)[1:]
        i_sum = np.bincount(flat[~e], flat_p[~e], minlength=m)[1:]
        i_cnt = np.bincount(flat[~e], minlength=m)[1:]
        out[nodes, 1] = np.log(np.maximum(area, 1) / size)
        out[nodes, 4] = b_sum / np.maximum(b_cnt, 1)
        out[nodes, 5] = np.where(i_cnt > 0, i_sum / np.maximum(i_cnt, 1), out[nodes, 4])
    return out


def level_partitions(tree: SegmentationTree, altitudes: np.ndarray):
    """Per distinct altitude ``t``: the nodes alive at ``t`` (``alt_i ≤ t < alt_parent``) as a
    leaf -> node map."""
    alt = np.asarray(altitudes, np.float64)
    parent = tree.parent
    top = np.where(parent >= 0, alt[np.maximum(parent, 0)], np.inf)
    for t in np.unique(alt):
        alive = (alt <= t) & (top > t)
        owner = np.full(tree.num_nodes, -1, dtype=np.int64)
        for leaf in tree.leaves:
            node = int(leaf)
            while node != -1 and not alive[node]:
                node = int(parent[node])
            owner[leaf] = node
        yield t, owner


def pair_features(tree: SegmentationTree, altitudes: np.ndarray, prob: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``(edges (E, 2), f^pair (E, 3))`` over adjacent coexisting nodes (module docstring)."""
    found: dict[tuple[int, int], tuple[float, float]] = {}
    for _, owner in level_partitions(tree, altitudes):
        pix = owner[tree.leaf_map]
        if np.any(pix < 0):
            pix = np.where(pix < 0, tree.num_nodes, pix)
        adj = region_adjacency(pix, tree.num_nodes + 1)
        if not adj.n_edges:
            continue
        mean = adj.boundary_mean(prob)
        length = adj.boundary_length()
        for (a, b), m, ln in zip(adj.edges.tolist(), mean.tolist(), length.tolist()):
            if b >= tree.num_nodes or (a, b) in found:
                continue
            found[(a, b)] = (m, ln)
    if not found:
        return np.zeros((0, 2), np.int64), np.zeros((0, len(PAIR_COLUMNS)))
    edges = np.array(sorted(found), dtype=np.int64)
    feats = np.array([[1.0, found[tuple(e)][0], np.log(found[tuple(e)][1])] for e in edges.tolist()])
    return edges, feats


def rgbd_features(rgb: np.ndarray, scene, tree: SegmentationTree) -> np.ndarray:
    """``(R, 128)`` Table 7.2 non-SIFT features of every node (one pass per depth layer)."""
    out = np.zeros((tree.num_nodes, N_STRUCTURE), np.float32)
    for layer, nodes in layer_maps(tree):
        present = np.unique(layer)
        present = present[present > 0]
        if present.size == 0:
            continue
        # structure_features wants regions 1..R without gaps
        lut = np.zeros(nodes.size + 1, np.int64)
        lut[present] = np.arange(1, present.size + 1)
        feats = structure_features(rgb, lut[layer], scene)
        out[nodes[present - 1]] = feats
    return out


def sift_features(rgb: np.ndarray, tree: SegmentationTree, book: SiftCodebook, *, step: int = 12) -> np.ndarray:
    """``(R, atoms)`` bag of sparse-coded SIFT per node: ``|codes|`` max-pooled over the node's
    keypoints (pooled over leaves, then up the tree: max is associative), L2-normalised."""
    leaf_regions = tree.leaf_map + 1
    owner, desc = region_descriptors(rgb, leaf_regions, step=step)
    out = np.zeros((tree.num_nodes, book.size), np.float32)
    if len(desc):
        np.maximum.at(out, owner - 1, np.abs(book.encode(desc)))
    depth = node_depths(tree.parent)
    for i in np.argsort(-depth, kind="stable"):
        p = tree.parent[i]
        if p >= 0:
            np.maximum(out[p], out[i], out=out[p])
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.maximum(norm, 1e-9)


def node_windows(rgb: np.ndarray, tree: SegmentationTree, masking: str, *,
                 config: WindowConfig | None = None, downsample_to: int | None = None,
                 mean: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Test-time windows of every node: ``(windows (M, S, S, 3), node of each (M,))``; nodes
    under 20×20 px have none. ``downsample_to`` area-averages each window right away (memory)."""
    from nyud.baselines.features.cnn import downsample

    config = config or WindowConfig()
    masks_by_layer = layer_maps(tree)
    image_mean = np.asarray(rgb, np.float32).reshape(-1, 3).mean(axis=0)  # once, not per node
    wins, owners = [], []
    for layer, nodes in masks_by_layer:
        for k, node in enumerate(nodes.tolist()):
            mask = layer == k + 1
            w = region_windows(rgb, mask, masking, mean=mean, image_mean=image_mean, config=config)
            if len(w):
                wins.append(downsample(w, downsample_to) if downsample_to else w)
                owners.append(node)
    size = downsample_to or config.size
    if not wins:
        return np.zeros((0, size, size, 3), np.float32), np.zeros(0, np.int64)
    return np.concatenate(wins), np.asarray(owners, np.int64)


def cnn_features(rgb: np.ndarray, tree: SegmentationTree, extractor, *, masking: str = "masked",
                 downsample_to: int | None = None) -> np.ndarray:
    """``(R, D + 1)``: the extractor's features of each node's window, and a ``no_window`` flag
    (1 for nodes whose window is skipped, whose features are 0)."""
    wins, owners = node_windows(rgb, tree, masking, downsample_to=downsample_to)
    feats = extractor.transform(wins) if len(wins) else None
    dim = feats.shape[1] if feats is not None else int(getattr(getattr(extractor, "config", None), "hidden", 0))
    out = np.zeros((tree.num_nodes, dim + 1), np.float32)
    out[:, -1] = 1.0
    if feats is not None:
        out[owners, :dim] = feats
        out[owners, -1] = 0.0
    return out
