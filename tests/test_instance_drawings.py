"""Figures 6.2-6.4 drawers: unexplained pixels stay grey, the figure has a legend, the right methods."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from nyud.leaderboard import drawings
from nyud.leaderboard.drawers.exemplars import _draw, overlay


def test_overlay_keeps_unexplained_pixels_grey():
    rgb = np.zeros((2, 2, 3), np.uint8)
    rgb[..., 0] = 90   # a red-ish image: grey-scale is (30, 30, 30)
    out = overlay(rgb, np.array([[0, 1], [0, 2]]))
    np.testing.assert_array_equal(out[0, 0], [30, 30, 30])
    assert len(set(out[0, 1].tolist())) > 1          # painted: not grey


def test_exemplar_drawers_apply_to_their_figures_and_draw_with_a_legend():
    by_name = {d.name: d for d in drawings.drawers("instance")}
    result = lambda m: SimpleNamespace(method=m)  # noqa: E731
    assert by_name["exemplar-stage1"].applies(result("instance-exemplar-subselection"))
    assert by_name["exemplar-stage2"].applies(result("instance-exemplar-pixels-input"))
    assert by_name["exemplar-stage2"].applies(result("instance-exemplar-superpixels"))
    assert not by_name["exemplar-stage2"].applies(result("instance-exemplar-two-stage"))
    assert by_name["exemplar-joint"].applies(result("instance-exemplar-joint-uap"))
    labels = np.zeros((30, 40), np.uint16)
    labels[10:20, 10:30] = 1
    predicted = labels.copy()
    predicted[10:20, 25:30] = 0
    view = SimpleNamespace(annotation=SimpleNamespace(labels=labels, instances=(labels > 0).astype(np.uint16)),
                           prediction_png=lambda: predicted, rgb=np.full((30, 40, 3), 120, np.uint8),
                           result=result("instance-exemplar-subselection"), frame_id="f")
    fig = _draw(view, "Figure 6.2")
    assert drawings.has_legend(fig)
    assert f"{100 * (predicted > 0).mean():.0f}% of pixels explained" in fig.axes[2].get_title()
