"""Which synchronised frames of a scene to keep (thesis §3.2.2–§3.2.3).

Policies, all pure functions on arrays/lists:

- :func:`select_every` — one frame every ``period`` seconds (NYU V1 "extracted frames every 2–3
  seconds", §3.2.2);
- :func:`select_distinct_viewpoints` — NYU V2's "at most three frames [per room] carefully chosen
  to ensure each image provided a distinct viewpoint" (§3.2.3), automated as greedy farthest-point
  sampling on an image descriptor (:func:`viewpoint_descriptor`);
- :func:`sharpness` / :func:`sharp_mask` — blur rejection with the variance of the Laplacian;
- :func:`select_labelled` — exactly the frames that have a LabelMe file
  ``DIR/<scene>/<depth stem>.xml`` (how the labelled subset is extracted).

:func:`parse_policy` turns the CLI's ``--select`` text into a :class:`SelectionPolicy`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nyud.errors import UserError

__all__ = [
    "SelectionPolicy",
    "parse_policy",
    "select_every",
    "sharpness",
    "sharp_mask",
    "viewpoint_descriptor",
    "descriptor_distances",
    "farthest_point_order",
    "select_distinct_viewpoints",
    "select_labelled",
]

#: thumbnail size (width, height) of the viewpoint descriptor
DESCRIPTOR_SIZE = (32, 24)


def select_every(times: Sequence[float], period: float) -> list[int]:
    """Indices of one frame every ``period`` seconds.

    The first frame is kept; after a kept frame at time ``t`` the next kept one is the first
    frame with time ``>= t + period``. ``times`` must be in capture order (non-decreasing).

    >>> select_every([0.0, 0.9, 2.0, 2.5, 4.1, 5.0], 2.0)
    [0, 2, 4]
    """
    if not period > 0:
        raise UserError("the selection period must be positive seconds", field="every",
                        expected="> 0", got=period)
    keep: list[int] = []
    next_time = -np.inf
    for i, t in enumerate(times):
        if t >= next_time:
            keep.append(i)
            next_time = t + period
    return keep


def sharpness(gray: np.ndarray) -> float:
    """Variance of the Laplacian of a grayscale image: the blur measure.

    ``S = Var(∇²I)`` with the 3x3 Laplacian kernel ``[[0,1,0],[1,-4,1],[0,1,0]]`` on intensities
    in [0, 255] (Pech-Pacheco et al., ICPR 2000, "Diatom autofocusing in brightfield
    microscopy"). Motion blur removes high spatial frequencies, so a blurred frame has a small
    Laplacian variance relative to sharp frames of the same scene.
    """
    import cv2

    gray = np.asarray(gray)
    if gray.ndim == 3:
        gray = cv2.cvtColor(np.ascontiguousarray(gray), cv2.COLOR_RGB2GRAY)
    lap = cv2.Laplacian(gray.astype(np.float64), cv2.CV_64F, ksize=1)
    return float(lap.var())


def sharp_mask(scores: Sequence[float], *, relative: float | None = 0.5,
               absolute: float | None = None) -> np.ndarray:
    """Which frames are sharp enough: ``score >= relative * median(scores)`` and ``>= absolute``.

    The relative test adapts to the scene (texture-poor rooms have low scores everywhere);
    the absolute one is an optional floor. Either may be ``None`` to switch it off.
    """
    scores = np.asarray(scores, dtype=np.float64)
    keep = np.ones(scores.shape, dtype=bool)
    if scores.size == 0:
        return keep
    if relative is not None:
        keep &= scores >= relative * float(np.median(scores))
    if absolute is not None:
        keep &= scores >= absolute
    return keep


def viewpoint_descriptor(rgb: np.ndarray, depth: np.ndarray | None = None) -> np.ndarray:
    """A small vector that changes when the camera's viewpoint changes.

    The grayscale image and (if given) the depth map are area-averaged to a 32x24 thumbnail;
    each thumbnail is standardised (zero mean, unit variance; depth holes take the mean) so
    that exposure and scale do not count, and the two are concatenated (the depth part
    weighted equally with the image part). Two frames from the same viewpoint have nearly equal
    descriptors; a turned or moved camera changes the layout of both thumbnails.
    """
    import cv2

    gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY).astype(np.float32)
    parts = [_standardise(cv2.resize(gray, DESCRIPTOR_SIZE, interpolation=cv2.INTER_AREA))]
    if depth is not None:
        d = np.asarray(depth, dtype=np.float32)
        valid = np.isfinite(d) & (d > 0)
        fill = float(d[valid].mean()) if valid.any() else 0.0
        d = np.where(valid, d, fill).astype(np.float32)
        parts.append(_standardise(cv2.resize(d, DESCRIPTOR_SIZE, interpolation=cv2.INTER_AREA)))
    return np.concatenate([p.ravel() for p in parts]) / np.sqrt(len(parts))


def _standardise(image: np.ndarray) -> np.ndarray:
    image = image.astype(np.float64)
    std = image.std()
    return (image - image.mean()) / (std if std > 0 else 1.0)


def descriptor_distances(descriptors: np.ndarray) -> np.ndarray:
    """Pairwise Euclidean distances between descriptor rows, ``(N, N)``."""
    x = np.asarray(descriptors, dtype=np.float64)
    sq = np.sum(x * x, axis=1)
    d2 = sq[:, None] + sq[None, :] - 2.0 * x @ x.T
    np.maximum(d2, 0.0, out=d2)
    np.fill_diagonal(d2, 0.0)
    return np.sqrt(d2)


def farthest_point_order(dist: np.ndarray, k: int) -> list[int]:
    """Greedy farthest-point sampling of ``k`` items from a distance matrix.

    The first item is the one with the largest total distance to all others (the most
    atypical view); each next one maximises its minimum distance to those already chosen.
    Ties go to the lowest index, so the result is deterministic.
    """
    n = dist.shape[0]
    if n == 0 or k <= 0:
        return []
    chosen = [int(np.argmax(dist.sum(axis=1)))]
    nearest = dist[chosen[0]].copy()
    while len(chosen) < min(k, n):
        nearest[chosen] = -1.0
        nxt = int(np.argmax(nearest))
        chosen.append(nxt)
        nearest = np.minimum(nearest, dist[nxt])
    return chosen


def select_distinct_viewpoints(descriptors: np.ndarray, k: int = 3) -> list[int]:
    """NYU V2 policy: at most ``k`` frames per scene, as different in viewpoint as possible.

    Greedy farthest-point sampling (:func:`farthest_point_order`) on the Euclidean distance
    between :func:`viewpoint_descriptor` vectors; returns the chosen indices in capture order.
    Greedy farthest-point is within a factor 2 of the best max-min spread (Gonzalez 1985).
    """
    descriptors = np.asarray(descriptors, dtype=np.float64)
    if descriptors.ndim != 2:
        raise ValueError("descriptors must be an (N, D) array")
    return sorted(farthest_point_order(descriptor_distances(descriptors), k))


def select_labelled(scene_id: str, stems: Sequence[str], labelled_dir: str | Path) -> list[int]:
    """Indices of the frames that have ``labelled_dir/<scene_id>/<stem>.xml``."""
    folder = Path(labelled_dir) / scene_id
    return [i for i, stem in enumerate(stems) if (folder / f"{stem}.xml").is_file()]


@dataclass(frozen=True)
class SelectionPolicy:
    """What ``--select`` asked for.

    kind
        ``"all"``, ``"every"`` (``period`` seconds), ``"distinct"`` (NYU V2, ``count`` per
        scene) or ``"labelled"`` (``folder`` of LabelMe XML).
    reject_blur
        Relative blur threshold for :func:`sharp_mask` (``None``: keep blurred frames).
    """

    kind: str = "all"
    period: float | None = None
    count: int = 3
    folder: Path | None = None
    reject_blur: float | None = None

    @property
    def needs_images(self) -> bool:
        """Whether the policy has to decode frames to decide (viewpoints or blur)."""
        return self.kind == "distinct" or self.reject_blur is not None

    def describe(self) -> str:
        text = {"all": "all", "every": f"every:{self.period}", "distinct": f"nyu-v2:{self.count}",
                "labelled": f"labelled:{self.folder}"}[self.kind]
        return text + (f" (reject blur < {self.reject_blur} x median)" if self.reject_blur else "")


def parse_policy(text: str, *, reject_blur: float | None = None) -> SelectionPolicy:
    """Parse ``all`` | ``every:SECONDS`` | ``nyu-v2[:K]`` | ``labelled:DIR``."""
    kind, _, value = text.partition(":")
    if kind == "all" and not value:
        return SelectionPolicy("all", reject_blur=reject_blur)
    if kind == "every":
        try:
            period = float(value)
        except ValueError:
            period = float("nan")
        if not period > 0:
            raise UserError("--select every:SECONDS needs a positive number of seconds",
                            field="select", expected="every:2.5", got=text)
        return SelectionPolicy("every", period=period, reject_blur=reject_blur)
    if kind in ("nyu-v2", "distinct"):
        try:
            count = int(value) if value else 3
        except ValueError:
            count = 0
        if count < 1:
            raise UserError("--select nyu-v2:K needs a positive frame count", field="select",
                            expected="nyu-v2 or nyu-v2:3", got=text)
        return SelectionPolicy("distinct", count=count, reject_blur=reject_blur)
    if kind == "labelled" and value:
        if reject_blur is not None:
            # the labelled set is fixed by the annotations: dropping a frame would lose labels
            raise UserError("blur rejection cannot be combined with labelled:DIR selection",
                            field="reject-blur", expected="no --reject-blur", got=reject_blur)
        folder = Path(value)
        if not folder.is_dir():
            raise UserError("the labelled folder does not exist", path=folder, field="select")
        return SelectionPolicy("labelled", folder=folder, reject_blur=reject_blur)
    raise UserError("unknown frame selection", field="select",
                    expected="all | every:SECONDS | nyu-v2[:K] | labelled:DIR", got=text)
