"""Support-relation drawings on example frames, for the plots and the page.

The drawing itself belongs to the annotations part (``nyud.annotations.drawing``, the code
behind ``nyud support show``); this module only picks example frames of the dataset version the
support results were scored on, asks that module to draw their ground-truth support relations,
and saves the pictures. When the drawing module or the dataset is not available the drawings are
skipped with the reason, never replaced by something else.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from pathlib import Path

from nyud.io import atomic_write_bytes

EXAMPLES = 2


def _drawing_module():
    try:
        return importlib.import_module("nyud.annotations.drawing")
    except ImportError:
        return None


def support_drawings(results: Sequence, folder: Path, *, datasets_root=None):
    """Draw the support relations of a few test frames of the support results' dataset.

    Returns ``(plots, skipped)``: :class:`nyud.leaderboard.plots.Plot` objects written and
    ``(name, reason)`` pairs for what could not be drawn.
    """
    from nyud.leaderboard.plots import Plot

    support = [r for r in results if r.task == "support"]
    if not support:
        return [], [("support-drawings", "no support results")]
    drawing = _drawing_module()
    render = getattr(drawing, "render_support", None) if drawing else None
    if render is None:
        return [], [("support-drawings", "nyud.annotations.drawing.render_support is not available "
                                         "in this installation")]
    try:
        from nyud.cli.common import default_store_root
        from nyud.store import DatasetStore

        ds = DatasetStore(datasets_root or default_store_root()).open(
            support[0].dataset_name, support[0].dataset_version)
    except Exception as exc:  # noqa: BLE001 - any failure only means "no drawing"
        return [], [("support-drawings", f"dataset {support[0].dataset} not readable: {exc}")]
    split_set = support[0].split_set
    frame_ids = ds.splits.get(split_set, {}).get(support[0].split, []) or ds.frame_ids
    plots = []
    for frame_id in frame_ids[:EXAMPLES]:
        annotation = ds.read_annotation(frame_id)
        if annotation is None or not annotation.support:
            continue
        title = f"Ground-truth support relations: {frame_id}"
        png = render(annotation, ds.read_frame(frame_id).rgb, title)
        path = folder / ("support-" + frame_id.replace("/", "__") + ".png")
        atomic_write_bytes(path, png)
        plots.append(Plot(f"{support[0].dataset}/{path.stem}", title,
                          f"Ground-truth support relations of test frame {frame_id} (dataset "
                          f"{support[0].dataset}): arrows from the supported region to its supporter; "
                          "solid green = from below, dashed orange = from behind.", [path]))
    if not plots:
        return [], [("support-drawings", f"no test frame of {support[0].dataset} has support relations")]
    return plots, []
