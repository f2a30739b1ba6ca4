"""The scene-completion drawer (leaderboard/drawers/completion.py) on a hand-made voxel grid."""

from __future__ import annotations

import io
from types import SimpleNamespace

import numpy as np

from nyud.leaderboard import drawings
from nyud.leaderboard.drawers.common import hex_rgb
from nyud.leaderboard.drawers.completion import (
    BOTH,
    EMPTY,
    PREDICTED_ONLY,
    TRUTH_ONLY,
    draw_completion,
    projection,
)


def _grid():
    shape = (4, 3, 5)                       # (Z, Y, X)
    occupied = np.zeros(shape, bool)
    evaluated = np.ones(shape, bool)
    evaluated[:, :, 4] = False              # column x = 4 is never scored
    occupied[1, 2, 1] = True                # a true cell, predicted
    occupied[2, 0, 3] = True                # a true cell, missed
    occupied[0, :, 4] = True                # true but not evaluated: not drawn
    predicted = np.zeros(shape, bool)
    predicted[1, 0, 1] = True               # same (z, x) column as the true cell, another height
    predicted[3, 1, 0] = True               # a false cell
    return predicted, occupied, evaluated


def test_projection_from_above_marks_columns_by_their_evaluated_cells():
    predicted, occupied, evaluated = _grid()
    top = projection(predicted, occupied, evaluated, axis=1)   # (Z, X)
    assert top.shape == (4, 5, 3)
    colour = {tuple(hex_rgb(c)): c for c in (BOTH, TRUTH_ONLY, PREDICTED_ONLY, EMPTY)}
    assert colour[tuple(top[1, 1])] == BOTH            # true and predicted in that column
    assert colour[tuple(top[2, 3])] == TRUTH_ONLY
    assert colour[tuple(top[3, 0])] == PREDICTED_ONLY
    assert colour[tuple(top[0, 0])] == EMPTY
    assert tuple(top[0, 4]) == (255, 255, 255)         # not evaluated: white, its truth ignored
    side = projection(predicted, occupied, evaluated, axis=2)  # (Z, Y)
    assert colour[tuple(side[1, 2])] == TRUTH_ONLY and colour[tuple(side[1, 0])] == PREDICTED_ONLY


def test_draw_completion_reads_the_submission_grid_and_has_a_legend():
    predicted, occupied, evaluated = _grid()
    buffer = io.BytesIO()
    np.savez(buffer, occupancy=predicted)
    frame_id = "room_0001/d-1.0-1"
    submission = SimpleNamespace(files=[f"{frame_id}.npz", "manifest.json"], read=lambda name: buffer.getvalue())
    dataset = SimpleNamespace(
        read_extras=lambda fid: {"completion_occupied": occupied, "completion_evaluated": evaluated},
        read_frame=lambda fid: SimpleNamespace(rgb=np.zeros((30, 40, 3), np.uint8)))
    view = drawings.FrameView(SimpleNamespace(method="completion-x", dataset="tiny@1.0.0"), frame_id, dataset,
                              submission, per_image={"completion_accuracy": 0.75})
    fig = draw_completion(view)
    assert drawings.has_legend(fig)
    assert "75.0 %" in fig._suptitle.get_text()
    assert "completion-views" in {d.name for d in drawings.drawers("completion")}
