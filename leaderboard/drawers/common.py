"""Small helpers shared by the drawers: figures, overlays, legend patches."""

from __future__ import annotations

import numpy as np

#: correct / wrong colours of every drawing (colour-blind safe pair, thesis Fig. 7.2 uses green/red)
CORRECT = "#1a9850"
WRONG = "#d73027"
NOT_SCORED = "#9e9e9e"


def figure(panels: int, image_shape: tuple[int, int], *, width_per_panel: float = 4.2):
    """A constrained-layout figure with ``panels`` image axes side by side, room for a legend below."""
    from matplotlib.figure import Figure

    height, width = image_shape
    panel_height = width_per_panel * height / max(width, 1)
    fig = Figure(figsize=(width_per_panel * panels, panel_height + 1.1), layout="constrained")
    axes = fig.subplots(1, panels, squeeze=False)[0]
    for ax in axes:
        ax.set_axis_off()
        # hidden, not only switched off: an axes with a title otherwise lays out its (never
        # drawn) y ticks at every layout pass and draw, a fifth of a drawing's time; same pixels
        ax.xaxis.set_visible(False)
        ax.yaxis.set_visible(False)
    return fig, list(axes)


def dim(rgb: np.ndarray, factor: float = 0.55) -> np.ndarray:
    """The RGB image darkened and slightly desaturated, as a background for overlays."""
    grey = rgb.astype(np.float64).mean(axis=2, keepdims=True)
    mixed = 0.6 * rgb.astype(np.float64) + 0.4 * grey
    return (mixed * factor).clip(0, 255).astype(np.uint8)


def paint(image: np.ndarray, mask: np.ndarray, colour, alpha: float = 0.6) -> np.ndarray:
    """``image`` with ``mask`` blended towards ``colour`` (hex or RGB 0..255)."""
    rgb = np.array(hex_rgb(colour) if isinstance(colour, str) else colour, dtype=np.float64)
    return paint_pixels(image, np.flatnonzero(mask), rgb, alpha)


def paint_pixels(image: np.ndarray, index: np.ndarray, colours: np.ndarray, alpha: float) -> np.ndarray:
    """``image`` with the flat pixels ``index`` blended towards ``colours`` (one RGB 0..255, or
    one row per pixel): ``(1 - alpha) * image + alpha * colour``."""
    out = image.copy() if image.dtype == np.uint8 else np.clip(image, 0, 255).astype(np.uint8)
    # only these pixels are blended, addressed as rows of the (H*W, 3) view (a drawing paints
    # dozens of small masks on one image; boolean indexing of (H, W, 3) is slower)
    blended = (1 - alpha) * np.take(np.asarray(image).reshape(-1, image.shape[-1]), index, axis=0).astype(np.float64)
    blended += alpha * colours
    out.reshape(-1, out.shape[-1])[index] = np.clip(blended, 0, 255).astype(np.uint8)
    return out


def hex_rgb(colour: str) -> tuple[int, int, int]:
    colour = colour.lstrip("#")
    return tuple(int(colour[i:i + 2], 16) for i in (0, 2, 4))


def patches(items) -> list:
    """Legend handles for ``[(label, colour), ...]`` (``colour`` may be ``(colour, hatch)``)."""
    from matplotlib.patches import Patch

    handles = []
    for label, colour in items:
        if isinstance(colour, tuple):
            handles.append(Patch(facecolor=colour[0], edgecolor="black", hatch=colour[1], label=label))
        else:
            handles.append(Patch(facecolor=colour, edgecolor="black", label=label))
    return handles


def legend_below(fig, handles, ncol: int | None = None) -> None:
    fig.legend(handles=handles, loc="outside lower center", ncol=ncol or min(len(handles), 4),
               fontsize=8, frameon=False)


def boundaries(regions: np.ndarray) -> np.ndarray:
    """Pixels whose right or lower neighbour lies in another region (a one-pixel outline).

    Drawn as pixels, not as ``contour`` lines: a contour per region id costs about a second
    per frame of 50 regions, this a few milliseconds.
    """
    regions = np.asarray(regions)
    edge = np.zeros(regions.shape, bool)
    edge[:, :-1] |= regions[:, :-1] != regions[:, 1:]
    edge[:-1, :] |= regions[:-1, :] != regions[1:, :]
    return edge
