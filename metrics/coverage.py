"""Instance segmentation: segmentation covering, purity, coverage loss and surrogate loss.

Definitions (thesis section 5.6; Hoiem et al. [17] for weighted coverage)
------------------------------------------------------------------------
``Overlap(r, s) = |r ∩ s| / |r ∪ s|``  (eq. 5.14)

weighted coverage of ground truth ``G`` by segmentation ``S``::

    C_w(G, S) = Σ_g |r_g| max_s Overlap(r_g, r_s) / Σ_g |r_g|

unweighted coverage::

    C_u(G, S) = (1 / |G|) Σ_g max_s Overlap(r_g, r_s)

Eq. 5.15 divides by the image size ``|I|``; on fully labelled images the two agree, and the
denominator ``Σ_g |r_g|`` (the issue's and the NYU evaluation's) keeps a perfect segmentation at 1
when part of the image is unlabelled. :func:`coverage_loss` offers both normalisations.

Conventions (``convention="nyu"``, the default, as the NYU evaluation)
-------------------------------------------------------------------
- ground-truth regions are the ids of ``target`` other than ``target_void`` (0): with
  :func:`gt_region_ids` these are the ``(label, instance)`` pairs other than unlabelled;
- predicted id ``prediction_void`` (0) means "no region": such pixels belong to no proposed
  region (they only lower the overlaps of the regions they would have covered);
- a predicted region's size ``|r_s|`` counts all its pixels, including those over
  ground-truth-unlabelled areas, so they enlarge the union;
- ids may be any integers, contiguous or not (overlaps come from one joint histogram,
  :mod:`nyud.metrics.overlap`);
- the dataset score is the mean of the per-image scores (images without ground-truth regions are
  skipped).

``convention="bsds"`` is the BSDS500 segmentation-covering convention (Arbelaez et al., PAMI
2011): the whole image is evaluated (every id of both images is a region, none is void) and the
dataset score is pooled, ``Σ_images Σ_g |r_g| max_s O / Σ_images |I|`` (and, unweighted, the mean
over all ground-truth regions of the dataset).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from nyud.errors import ValidationError
from nyud.metrics.overlap import JointHistogram, iou_matrix, joint_histogram

CONVENTIONS = ("nyu", "bsds")


@dataclass(frozen=True)
class CoverageSettings:
    """Which ids are void and how per-image scores combine over a dataset."""

    target_void: int | None = 0
    prediction_void: int | None = 0
    pooled: bool = False

    @classmethod
    def of(cls, convention: str) -> CoverageSettings:
        if convention == "nyu":
            return cls(0, 0, False)
        if convention == "bsds":
            return cls(None, None, True)
        raise ValueError(f"convention must be one of {CONVENTIONS}, got {convention!r}")


def gt_region_ids(labels: np.ndarray, instances: np.ndarray) -> np.ndarray:
    """One id per ``(label, instance)`` pair, 0 for unlabelled, in NYU order (uint16 when every
    id fits 16 bits, as for NYU's 894 names, else int64).

    ``id = label * (max_instance + 1) + instance``: ids sort like the pairs (label, then
    instance) as NYU's ``get_instance_masks`` does, without the O(N log N) ``unique`` of
    :func:`nyud.regions.region_map` (the ids are not renumbered 1..R).
    """
    labels = np.asarray(labels)
    instances = np.asarray(instances)
    if labels.shape != instances.shape:
        raise ValidationError("labels and instances differ in shape", field="instances",
                              expected=labels.shape, got=instances.shape)
    base = int(instances.max()) + 1 if instances.size else 1
    top = int(labels.max()) if labels.size else 0
    if (labels.dtype.kind == "u" and instances.dtype.kind == "u" and labels.dtype.itemsize <= 2
            and instances.dtype.itemsize <= 2 and (top + 1) * base <= 65536):
        # the ids fit 16 bits: uint16 (exact), so the joint histogram counts 16-bit codes
        ids = np.multiply(labels, np.uint16(base), dtype=np.uint16)
        ids += instances
        return ids
    ids = labels.astype(np.int64)
    ids *= base
    ids += instances
    return ids


@dataclass(frozen=True)
class CoverageResult:
    """Coverage of one image, with the per-ground-truth-region details.

    Attributes
    ----------
    weighted, unweighted
        ``C_w`` and ``C_u`` (NaN when the image has no ground-truth region).
    gt_ids, gt_sizes
        Ground-truth region ids and pixel counts ``|r_g|``.
    best_overlap
        ``max_s Overlap(r_g, r_s)`` per ground-truth region (0 if nothing overlaps).
    best_match
        The predicted id reaching it (:data:`NO_MATCH`, the smallest int64, when no predicted
        region overlaps the ground-truth region).
    weighted_sum
        ``Σ_g |r_g| max_s O`` (the numerator of ``C_w``).
    total
        The denominator of ``C_w``: ``Σ_g |r_g|`` (NYU) or the image size (BSDS, the same).
    """

    weighted: float
    unweighted: float
    gt_ids: np.ndarray
    gt_sizes: np.ndarray
    best_overlap: np.ndarray
    best_match: np.ndarray
    weighted_sum: float
    total: int

    @property
    def num_regions(self) -> int:
        return int(self.gt_ids.size)

    def to_dict(self) -> dict:
        return {"weighted_coverage": _num(self.weighted), "unweighted_coverage": _num(self.unweighted)}


NO_MATCH = np.iinfo(np.int64).min


def _num(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


def _without(ids: np.ndarray, void: int | None) -> slice | np.ndarray | None:
    """Index keeping every id but ``void`` (a slice when, as usual, the void id sorts first)."""
    if void is None or ids.size == 0:
        return None
    if ids[0] == void:
        return slice(1, None)
    k = int(np.searchsorted(ids, void))
    if k < ids.size and ids[k] == void:
        return np.delete(np.arange(ids.size), k)
    return None


def _drop(hist: JointHistogram, target_void: int | None, prediction_void: int | None):
    counts, a_ids, b_ids = hist.counts, hist.a_ids, hist.b_ids
    a_sizes = counts.sum(axis=1)  # ground-truth sizes incl. pixels predicted "no region"
    b_sizes = counts.sum(axis=0)  # predicted sizes incl. pixels over unlabelled ground truth
    keep = _without(a_ids, target_void)
    if keep is not None:
        counts, a_ids, a_sizes = counts[keep], a_ids[keep], a_sizes[keep]
    keep = _without(b_ids, prediction_void)
    if keep is not None:
        counts, b_ids, b_sizes = counts[:, keep], b_ids[keep], b_sizes[keep]
    return counts, a_ids, a_sizes, b_ids, b_sizes


def coverage_from_histogram(hist: JointHistogram, settings: CoverageSettings = CoverageSettings()
                            ) -> CoverageResult:
    """Coverage from the joint histogram of (target, prediction); see the module docstring."""
    counts, gt_ids, gt_sizes, pred_ids, pred_sizes = _drop(hist, settings.target_void,
                                                           settings.prediction_void)
    if gt_ids.size == 0:
        z = np.zeros(0)
        return CoverageResult(float("nan"), float("nan"), gt_ids, gt_sizes, z,
                              np.zeros(0, dtype=np.int64), 0.0, 0)
    if pred_ids.size:
        union = np.add.outer(gt_sizes, pred_sizes)
        union -= counts
        np.maximum(union, 1, out=union)  # every row holds pixels, so only an empty pair is 0
        iou = np.divide(counts, union)
        arg = iou.argmax(axis=1)
        best = iou.max(axis=1)
        match = np.where(best > 0, pred_ids[arg], NO_MATCH)
    else:
        best = np.zeros(gt_ids.size)
        match = np.full(gt_ids.size, NO_MATCH, dtype=np.int64)
    total = int(gt_sizes.sum())
    weighted_sum = math.fsum((gt_sizes * best).tolist())
    weighted = weighted_sum / total if total else float("nan")
    unweighted = math.fsum(best.tolist()) / gt_ids.size
    return CoverageResult(weighted, unweighted, gt_ids, gt_sizes, best, match, weighted_sum, total)


def coverage_scores(prediction: np.ndarray, target: np.ndarray, *, convention: str = "nyu",
             target_void: int | None | str = "default",
             prediction_void: int | None | str = "default") -> CoverageResult:
    """Weighted and unweighted coverage of ``target`` by ``prediction`` (one image).

    Parameters
    ----------
    prediction
        Integer region-id image (any ids; ``prediction_void`` = no region).
    target
        Integer ground-truth region-id image, e.g. :func:`gt_region_ids` or
        :func:`nyud.regions.region_map` of labels and instances.
    convention
        ``"nyu"`` (default) or ``"bsds"``; see the module docstring.
    target_void, prediction_void
        Override the convention's void ids (``None`` = no void id).

    Examples
    --------
    >>> import numpy as np
    >>> gt = np.array([[1, 1, 2, 2]])
    >>> r = coverage_scores(np.array([[5, 5, 5, 9]]), gt)
    >>> r.best_overlap.tolist()     # region 1: 2/3 (with 5); region 2: max(1/4, 1/2) (with 9)
    [0.6666666666666666, 0.5]
    >>> r.weighted, r.unweighted    # (2 * 2/3 + 2 * 1/2) / 4 and (2/3 + 1/2) / 2
    (0.5833333333333333, 0.5833333333333333)
    """
    settings = _settings(convention, target_void, prediction_void)
    return coverage_from_histogram(joint_histogram(target, prediction), settings)


def _settings(convention: str, target_void, prediction_void) -> CoverageSettings:
    base = CoverageSettings.of(convention)
    return CoverageSettings(
        base.target_void if isinstance(target_void, str) else target_void,
        base.prediction_void if isinstance(prediction_void, str) else prediction_void,
        base.pooled,
    )


@dataclass
class CoverageAccumulator:
    """Streams images into dataset coverage; ``merge`` combines accumulators exactly.

    Per-image values are kept and summed with :func:`math.fsum` (correctly rounded, so the
    result does not depend on the order in which images or accumulators were combined: a dask
    run equals a single-process run bit for bit).
    """

    convention: str = "nyu"
    target_void: int | None | str = "default"
    prediction_void: int | None | str = "default"
    weighted: list[float] = field(default_factory=list)
    unweighted: list[float] = field(default_factory=list)
    weighted_sums: list[float] = field(default_factory=list)
    totals: list[int] = field(default_factory=list)
    best_overlaps: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.settings = _settings(self.convention, self.target_void, self.prediction_void)

    def update(self, prediction: np.ndarray, target: np.ndarray) -> CoverageResult:
        """Add one image; returns its :class:`CoverageResult`."""
        result = coverage_from_histogram(joint_histogram(target, prediction), self.settings)
        self.add(result)
        return result

    def add(self, result: CoverageResult) -> None:
        """Add an image's precomputed result."""
        if result.num_regions == 0:
            return
        self.weighted.append(result.weighted)
        self.unweighted.append(result.unweighted)
        self.weighted_sums.append(result.weighted_sum)
        self.totals.append(result.total)
        self.best_overlaps.extend(result.best_overlap.tolist())

    def merge(self, other: CoverageAccumulator) -> CoverageAccumulator:
        if other.settings != self.settings:
            raise ValueError("cannot merge coverage accumulators with different conventions")
        self.weighted += other.weighted
        self.unweighted += other.unweighted
        self.weighted_sums += other.weighted_sums
        self.totals += other.totals
        self.best_overlaps += other.best_overlaps
        return self

    @property
    def images(self) -> int:
        return len(self.weighted)

    def compute(self) -> dict:
        """``{"weighted_coverage", "unweighted_coverage", "images"}`` of everything seen."""
        n = len(self.weighted)
        if n == 0:
            return {"weighted_coverage": None, "unweighted_coverage": None, "images": 0}
        if self.settings.pooled:
            w = math.fsum(self.weighted_sums) / sum(self.totals)
            u = math.fsum(self.best_overlaps) / len(self.best_overlaps)
        else:
            w = math.fsum(self.weighted) / n
            u = math.fsum(self.unweighted) / n
        return {"weighted_coverage": w, "unweighted_coverage": u, "images": n}


@dataclass(frozen=True)
class PurityResult:
    """Purity of every proposed region: the share of it inside its dominant ground-truth region.

    ``purity_s = max_g |r_g ∩ r_s| / |r_s|``.
    """

    ids: np.ndarray
    sizes: np.ndarray
    purity: np.ndarray
    dominant: np.ndarray

    @property
    def mean(self) -> float:
        """Unweighted mean purity over the proposed regions."""
        return float(self.purity.mean()) if self.purity.size else float("nan")

    @property
    def weighted_mean(self) -> float:
        """Size-weighted mean purity ``Σ_s max_g |r_g ∩ r_s| / Σ_s |r_s|``."""
        total = int(self.sizes.sum())
        return float((self.purity * self.sizes).sum() / total) if total else float("nan")


def purity(prediction: np.ndarray, target: np.ndarray, *, target_void: int | None = 0,
           prediction_void: int | None = 0, count_unlabelled: bool = True) -> PurityResult:
    """Purity ``|r_g ∩ r_s| / |r_s|`` of each proposed region for its best ``g``.

    Parameters
    ----------
    count_unlabelled
        Whether pixels of ``r_s`` over ground-truth ``target_void`` count in ``|r_s|``
        (default True, the literal formula: unlabelled area lowers purity).
    """
    return purity_from_histogram(joint_histogram(prediction, target), target_void=target_void,
                                 prediction_void=prediction_void, count_unlabelled=count_unlabelled)


def purity_from_histogram(hist: JointHistogram, *, target_void: int | None = 0,
                          prediction_void: int | None = 0, count_unlabelled: bool = True) -> PurityResult:
    """:func:`purity` from the joint histogram of (prediction, target) (rows: proposed regions);
    ``JointHistogram(h.counts.T, h.b_ids, h.a_ids)`` turns a (target, prediction) one around."""
    counts, ids, gt_ids = hist.counts, hist.a_ids, hist.b_ids
    if prediction_void is not None:
        keep = ids != prediction_void
        counts, ids = counts[keep], ids[keep]
    sizes = counts.sum(axis=1)
    if target_void is not None:
        keep = gt_ids != target_void
        counts, gt_ids = counts[:, keep], gt_ids[keep]
        if not count_unlabelled:
            sizes = counts.sum(axis=1)
    if counts.shape[1] == 0:
        return PurityResult(ids, sizes, np.zeros(ids.size), np.full(ids.size, NO_MATCH))
    arg = counts.argmax(axis=1)
    inter = counts[np.arange(ids.size), arg]
    pur = np.where(sizes > 0, inter / np.maximum(sizes, 1), 0.0)
    dominant = np.where(inter > 0, gt_ids[arg], NO_MATCH)
    return PurityResult(ids, sizes, pur, dominant)


class PurityAccumulator:
    """Purity over a dataset: pooled ``Σ max_g |r_g ∩ r_s| / Σ |r_s|`` (integer counts) and the
    mean purity of all proposed regions (``math.fsum``); ``merge`` is exact."""

    def __init__(self, **options) -> None:
        self.options = options
        self.inside = 0
        self.pixels = 0
        self.purities: list[float] = []

    def update(self, prediction: np.ndarray, target: np.ndarray) -> PurityResult:
        result = purity(prediction, target, **self.options)
        self.add(result)
        return result

    def add(self, result: PurityResult) -> None:
        """Add an image's precomputed :class:`PurityResult`."""
        self.inside += int(np.round(result.purity * result.sizes).sum())
        self.pixels += int(result.sizes.sum())
        self.purities.extend(result.purity.tolist())

    def merge(self, other: PurityAccumulator) -> PurityAccumulator:
        if other.options != self.options:
            raise ValueError("cannot merge purity accumulators with different options")
        self.inside += other.inside
        self.pixels += other.pixels
        self.purities += other.purities
        return self

    def compute(self) -> dict:
        if not self.purities:
            return {"regions": 0}
        return {"purity": self.inside / self.pixels if self.pixels else 0.0,
                "mean_region_purity": math.fsum(self.purities) / len(self.purities),
                "regions": len(self.purities)}


def coverage_loss(prediction: np.ndarray, target: np.ndarray, *, normalize: str = "target",
                  target_void: int | None = 0, prediction_void: int | None = 0) -> float:
    """Coverage loss: the weighted coverage a segmentation leaves unattained.

    ``normalize="target"`` (default): ``Δ = 1 - C_w``. ``normalize="image"``: thesis eq. 5.16,
    ``Δ_W1 = (1/|I|) Σ_g |r_g| (1 - max_s Overlap(r_g, r_s))``.
    """
    result = coverage_scores(prediction, target, target_void=target_void,
                             prediction_void=prediction_void)
    if result.num_regions == 0:
        return 0.0
    if normalize == "target":
        return 1.0 - result.weighted
    if normalize == "image":
        return (result.total - result.weighted_sum) / np.asarray(target).size
    raise ValueError(f"normalize must be 'target' or 'image', got {normalize!r}")


def surrogate_loss(prediction: np.ndarray, target: np.ndarray, best: np.ndarray | float, *,
                   normalize: str = "target", **kwargs) -> float:
    """Loss relative to the best achievable cut (thesis eq. 5.22).

    ``Δ_W2(z, ȳ) = Δ_W1(y, ȳ) - Δ_W1(y, z)``, with ``z`` the best cut of the segmentation tree
    (:func:`nyud.metrics.cub.coverage_upper_bound`'s ``cut_map``), given as a region image or
    directly as its loss ``Δ_W1(y, z)``. It is 0 for the best cut and never negative for a cut of
    the same tree.
    """
    loss = coverage_loss(prediction, target, normalize=normalize, **kwargs)
    if np.ndim(best) == 0:
        return loss - float(best)
    return loss - coverage_loss(np.asarray(best), target, normalize=normalize, **kwargs)


def pairwise_overlap(prediction: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All overlaps: ``(target_ids, prediction_ids, IoU matrix)`` (rows = target ids)."""
    hist = joint_histogram(target, prediction)
    return hist.a_ids, hist.b_ids, iou_matrix(hist)
