"""Rasterisation against a slow, obvious implementation (even-odd ray casting per pixel)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from nyud.annotations.labelme import Shape, composite, shape_mask

H, W = 24, 32


def even_odd_inside(points: np.ndarray, x: float, y: float) -> bool:
    """Ray casting: a point is inside if a ray to +x crosses the boundary an odd number of times."""
    inside = False
    n = len(points)
    for i in range(n):
        (x1, y1), (x2, y2) = points[i], points[(i + 1) % n]
        if (y1 > y) != (y2 > y):
            if x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
                inside = not inside
    return inside


def distance_to_boundary(points: np.ndarray, x: float, y: float) -> float:
    best = np.inf
    p = np.array([x, y], float)
    for i in range(len(points)):
        a, b = points[i].astype(float), points[(i + 1) % len(points)].astype(float)
        ab = b - a
        t = 0.0 if not ab.any() else float(np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0, 1))
        best = min(best, float(np.hypot(*(p - a - t * ab))))
    return best


polygons = st.lists(st.tuples(st.integers(0, W - 1), st.integers(0, H - 1)), min_size=3, max_size=8)


@settings(max_examples=60, deadline=None)
@given(polygons)
def test_fill_is_the_even_odd_interior_plus_boundary_pixels(points):
    pts = np.array(points, float)
    mask = shape_mask(Shape("x", "polygon", pts, "p"), H, W)
    for y in range(H):
        for x in range(W):
            near_edge = distance_to_boundary(pts, x, y) <= 1.0
            if even_odd_inside(pts, x, y) and not near_edge:
                assert mask[y, x], (x, y)  # every interior pixel centre is filled
            if mask[y, x] and not even_odd_inside(pts, x, y):
                assert near_edge, (x, y)  # anything else filled touches the outline


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 20), st.integers(0, 14), st.integers(1, 12),
                          st.integers(1, 9)), min_size=1, max_size=6),
       st.sampled_from(["later", "smaller"]))
def test_composite_matches_painting_one_by_one(rects, overlap):
    masks, keys = [], []
    for k, (x, y, w, h) in enumerate(rects):
        m = np.zeros((H, W), bool)
        m[y:y + h, x:x + w] = True
        masks.append(m)
        keys.append((k % 3 + 1, k + 1))
    labels, instances = composite(masks, keys, H, W, overlap)
    order = list(range(len(masks)))
    if overlap == "smaller":
        order = sorted(order, key=lambda k: -int(masks[k].sum()))  # stable: file order on ties
    expect_l = np.zeros((H, W), np.uint16)
    expect_i = np.zeros((H, W), np.uint16)
    for k in order:
        expect_l[masks[k]], expect_i[masks[k]] = keys[k]
    np.testing.assert_array_equal(labels, expect_l)
    np.testing.assert_array_equal(instances, expect_i)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(polygons, st.integers(1, 3), st.integers(1, 4)), min_size=1, max_size=6),
       st.sampled_from(["later", "smaller"]))
def test_rasterize_equals_compositing_the_shape_masks(items, overlap):
    from nyud.annotations.labelme import rasterize

    shapes = [Shape("x", "polygon", np.array(p, float), f"s{k}") for k, (p, _, _) in enumerate(items)]
    keys = [(label, inst) for _, label, inst in items]
    fast = rasterize(shapes, keys, H, W, overlap)
    slow = composite([shape_mask(s, H, W) for s in shapes], keys, H, W, overlap)
    np.testing.assert_array_equal(fast[0], slow[0])
    np.testing.assert_array_equal(fast[1], slow[1])


def test_rasterize_with_labels_beyond_int16():
    from nyud.annotations.labelme import rasterize

    square = Shape("x", "polygon", np.array([[1, 1], [6, 1], [6, 6], [1, 6]], float), "a")
    tri = Shape("y", "polygon", np.array([[4, 4], [12, 4], [4, 12]], float), "b")
    for keys in ([(40000, 65535), (3, 7)], [(2, 1), (3, 7)]):
        fast = rasterize([square, tri], keys, H, W)
        slow = composite([shape_mask(square, H, W), shape_mask(tri, H, W)], keys, H, W)
        np.testing.assert_array_equal(fast[0], slow[0])
        np.testing.assert_array_equal(fast[1], slow[1])
        assert fast[0][2, 2] == keys[0][0] and fast[1][5, 5] == 7
