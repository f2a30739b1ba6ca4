"""Scene-completion drawings: predicted and true occupancy of the camera voxel grid, seen from
above and from the side (thesis section 8.5.2, the ``completion`` task).

The grid is the task's ``(Z, Y, X)`` camera-aligned 5 cm grid. Each view collapses one axis over
the *evaluated* cells only (inside the room and the view frustum): a column is "true" when any of
its evaluated cells is occupied in the truth, "predicted" when any is predicted occupied. Red =
true only (missed), green = predicted only (false), yellow = both, light grey = evaluated and
empty in both, white = not evaluated.
"""

from __future__ import annotations

import io

import numpy as np

from nyud.leaderboard.drawers.common import figure, hex_rgb, legend_below, patches
from nyud.leaderboard.drawings import Drawer, FrameView, NoDrawing, register

TRUTH_ONLY = "#e41a1c"
PREDICTED_ONLY = "#4daf4a"
BOTH = "#ffd92f"
EMPTY = "#d9d9d9"


def predicted_grid(view: FrameView) -> np.ndarray:
    """The submission's occupancy of this frame (scores thresholded at 0.5, as scored)."""
    sub = view._need_submission()
    name = next((n for n in sub.files if n.lower() == f"{view.frame_id}.npz".lower()), None)
    if name is None:
        raise NoDrawing(f"the submission has no {view.frame_id}.npz")
    with np.load(io.BytesIO(sub.read(name)), allow_pickle=False) as arrays:
        if "occupancy" in arrays:
            return np.asarray(arrays["occupancy"], bool)
        if "scores" in arrays:
            return np.asarray(arrays["scores"]) >= 0.5
    raise NoDrawing(f"{name} holds neither occupancy nor scores")


def projection(predicted: np.ndarray, occupied: np.ndarray, evaluated: np.ndarray, axis: int) -> np.ndarray:
    """RGB image of the grid collapsed along ``axis`` (module docstring's colours)."""
    truth = np.any(occupied & evaluated, axis=axis)
    pred = np.any(predicted & evaluated, axis=axis)
    seen = np.any(evaluated, axis=axis)
    image = np.full(truth.shape + (3,), 255, np.uint8)
    for mask, colour in ((seen, EMPTY), (truth & ~pred, TRUTH_ONLY), (pred & ~truth, PREDICTED_ONLY),
                         (truth & pred, BOTH)):
        image[mask] = hex_rgb(colour)
    return image


def draw_completion(view: FrameView):
    extras = view.dataset.read_extras(view.frame_id)
    if "completion_occupied" not in extras or "completion_evaluated" not in extras:
        raise NoDrawing(f"{view.result.dataset} has no completion ground truth for {view.frame_id}")
    occupied = np.asarray(extras["completion_occupied"], bool)
    evaluated = np.asarray(extras["completion_evaluated"], bool)
    predicted = predicted_grid(view)
    if predicted.shape != occupied.shape:
        raise NoDrawing(f"predicted grid {predicted.shape} is not the truth's {occupied.shape}")
    fig, axes = figure(3, view.rgb.shape[:2], width_per_panel=4.2)
    axes[0].imshow(view.rgb)
    axes[0].set_title(view.frame_id, fontsize=8)
    # top-down: rows = Z (far at the top), columns = X; side: rows = Y (down), columns = Z
    top = projection(predicted, occupied, evaluated, axis=1)[::-1]
    side = projection(predicted, occupied, evaluated, axis=2)
    axes[1].imshow(top, interpolation="nearest", aspect="equal")
    axes[1].set_title("from above (camera at the bottom)", fontsize=8)
    axes[2].imshow(side.transpose(1, 0, 2), interpolation="nearest", aspect="equal")
    axes[2].set_title("from the side (camera on the left)", fontsize=8)
    accuracy = view.per_image.get("completion_accuracy")
    suffix = f": accuracy {100 * accuracy:.1f} % on this frame" if isinstance(accuracy, int | float) else ""
    fig.suptitle(f"{view.result.method}: scene completion{suffix}", fontsize=10)
    legend_below(fig, patches([("true only (missed)", TRUTH_ONLY), ("predicted only", PREDICTED_ONLY),
                               ("both", BOTH), ("evaluated, empty", EMPTY)]), ncol=4)
    return fig


register(Drawer(
    name="completion-views", tasks=("completion",), draw=draw_completion,
    caption="Occupancy of the evaluated 5 cm cells seen from above and from the side: red = true "
            "only (missed), green = predicted only, yellow = both, grey = empty in both."))
