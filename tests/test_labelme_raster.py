"""Rasterisation against a slow, obvious implementation (even-odd ray casting per pixel)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from nyud.annotations.labelme import Shape, composite, shape_mask

H, W = 24, 32


def even_odd_inside(points: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Ray casting: a point is inside if a ray to +x crosses the boundary an odd number of times
    (edge by edge, over arrays of points)."""
    inside = np.zeros(np.broadcast(x, y).shape, dtype=bool)
    n = len(points)
    for i in range(n):
        (x1, y1), (x2, y2) = points[i], points[(i + 1) % n]
        if y1 == y2:
            continue  # a horizontal edge is never crossed by a horizontal ray
        straddles = (y1 > y) != (y2 > y)
        crossing_x = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= straddles & (x < crossing_x)
    return inside


def distance_to_boundary(points: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Euclidean distance of each point to the closed polyline."""
    best = np.full(np.broadcast(x, y).shape, np.inf)
    for i in range(len(points)):
        (ax, ay), (bx, by) = points[i].astype(float), points[(i + 1) % len(points)].astype(float)
        dx, dy = bx - ax, by - ay
        length2 = dx * dx + dy * dy
        t = np.zeros_like(best) if length2 == 0 else np.clip(((x - ax) * dx + (y - ay) * dy) / length2, 0, 1)
        best = np.minimum(best, np.hypot(x - ax - t * dx, y - ay - t * dy))
    return best


def test_reference_helpers_on_a_hand_case():
    square = np.array([[0, 0], [4, 0], [4, 4], [0, 4]], float)
    assert even_odd_inside(square, np.array(2.0), np.array(2.0))
    assert not even_odd_inside(square, np.array(5.0), np.array(2.0))
    assert distance_to_boundary(square, np.array(2.0), np.array(1.0)) == 1.0


polygons = st.lists(st.tuples(st.integers(0, W - 1), st.integers(0, H - 1)), min_size=3, max_size=8)


@settings(max_examples=150, deadline=None)
@given(polygons)
def test_fill_is_the_even_odd_interior_plus_boundary_pixels(points):
    pts = np.array(points, float)
    mask = shape_mask(Shape("x", "polygon", pts, "p"), H, W)
    y, x = np.mgrid[0:H, 0:W].astype(float)
    inside = even_odd_inside(pts, x, y)
    near_edge = distance_to_boundary(pts, x, y) <= 1.0
    assert mask[inside & ~near_edge].all()  # every interior pixel centre is filled
    assert near_edge[mask & ~inside].all()  # anything else filled touches the outline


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
