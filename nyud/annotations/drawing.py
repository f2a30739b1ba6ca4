"""Draw a frame's support relations over its image (``nyud support show``).

Each region is tinted with its own colour; an arrow goes from the supported region to its
supporter, anchored at each region's *pole of inaccessibility* (the pixel farthest from the
region's border, via ``cv2.distanceTransform``), which lies inside even non-convex regions.
Type 1 (from below) is a solid green arrow, type 2 (from behind) a dashed orange one; support
by the hidden floor is an arrow to the bottom edge of the image. Floor regions are marked "F".
"""

from __future__ import annotations

import io
from pathlib import Path

import cv2
import numpy as np

from nyud.io import atomic_write_bytes
from nyud.records import Annotation, RegionKey, SupportType

#: arrow style per support type: (colour, line style, legend text)
STYLES = {
    SupportType.FROM_BELOW: ("#2ca02c", "solid", "supported from below (1)"),
    SupportType.FROM_BEHIND: ("#ff7f0e", "dashed", "supported from behind (2)"),
}


def region_anchor(mask: np.ndarray) -> tuple[float, float]:
    """``(x, y)`` of the pixel of ``mask`` farthest from the region's border."""
    padded = np.pad(mask.astype(np.uint8), 1)
    distance = cv2.distanceTransform(padded, cv2.DIST_L2, 3)[1:-1, 1:-1]
    y, x = np.unravel_index(int(np.argmax(distance)), distance.shape)
    return float(x), float(y)


def region_anchors(annotation: Annotation) -> dict[RegionKey, tuple[float, float]]:
    """Anchor point of every region of the annotation."""
    out = {}
    for key in annotation.region_keys():
        mask = (annotation.labels == key.label) & (annotation.instances == key.instance)
        out[key] = region_anchor(mask)
    return out


def _tint(image: np.ndarray, annotation: Annotation, alpha: float = 0.45) -> np.ndarray:
    # blend each region with a colour from a fixed pseudo-random palette (stable per key)
    colours = np.zeros((*annotation.shape, 3), dtype=np.float64)
    labelled = annotation.labels > 0
    for key in annotation.region_keys():
        rng = np.random.default_rng(key.label * 65536 + key.instance)
        mask = (annotation.labels == key.label) & (annotation.instances == key.instance)
        colours[mask] = rng.integers(40, 256, size=3)
    out = image.astype(np.float64)
    out[labelled] = (1 - alpha) * out[labelled] + alpha * colours[labelled]
    return out.clip(0, 255).astype(np.uint8)


def render_support(annotation: Annotation, image: np.ndarray | None = None,
                   title: str | None = None, dpi: int = 100) -> bytes:
    """PNG bytes of the relations drawn over ``image`` (``(H, W, 3)`` uint8 RGB; default grey).

    Raises
    ------
    ValueError
        If the image does not have the annotation's size.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from nyud.annotations.support import floor_labels

    height, width = annotation.shape
    if image is None:
        image = np.full((height, width, 3), 128, dtype=np.uint8)
    if image.shape[:2] != (height, width):
        raise ValueError(f"image is {image.shape[1]}x{image.shape[0]}, annotation {width}x{height}")
    anchors = region_anchors(annotation)
    floor = floor_labels(annotation.names)
    strip = 0.75  # inches below the image for the title and the legend
    total = height / dpi + strip
    fig = Figure(figsize=(width / dpi, total), dpi=dpi)
    ax = fig.add_axes((0, strip / total, 1, (height / dpi) / total))
    ax.imshow(_tint(image, annotation))
    ax.set_axis_off()
    for key, (x, y) in anchors.items():
        name = annotation.names[key.label - 1] if key.label <= len(annotation.names) else str(key.label)
        text = f"F {name}" if key.label in floor else f"{name} {key.instance}"
        ax.text(x, y, text, fontsize=7, ha="center", va="center", color="white",
                bbox={"boxstyle": "round,pad=0.15", "fc": "black", "alpha": 0.55, "lw": 0})
    for rel in annotation.support:
        if rel.supported not in anchors:
            continue
        start = anchors[rel.supported]
        if rel.supporter is None:
            end = (start[0], height - 1.0)
        elif rel.supporter in anchors:
            end = anchors[rel.supporter]
        else:
            continue
        colour, style, _ = STYLES[SupportType(int(rel.type))]
        ax.annotate("", xy=end, xytext=start,
                    arrowprops={"arrowstyle": "-|>", "color": colour, "linestyle": style, "lw": 2,
                                "shrinkA": 4, "shrinkB": 4, "mutation_scale": 14})
        if rel.supporter is None:
            ax.text(end[0], end[1] - 4, "hidden floor", fontsize=6, ha="center", va="bottom",
                    color=colour)
    handles = [Line2D([0], [0], color=c, linestyle=s, lw=2, label=t) for c, s, t in STYLES.values()]
    fig.legend(handles=handles, loc="lower center", ncol=2, fontsize=8, frameon=False)
    if title:
        fig.text(0.5, (strip - 0.12) / total, title, fontsize=8, ha="center", va="top")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    return buffer.getvalue()


def save_support_png(path: str | Path, annotation: Annotation, image: np.ndarray | None = None,
                     title: str | None = None) -> Path:
    """Write :func:`render_support` to ``path`` atomically."""
    path = Path(path)
    atomic_write_bytes(path, render_support(annotation, image, title))
    return path
