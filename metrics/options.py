"""Scoring options: the metric conventions a result was computed with (recorded in it)."""

from __future__ import annotations

from dataclasses import dataclass

from nyud.errors import UserError
from nyud.metrics.extent import DEFAULT_WIDTHS

# ECCV'12 Consts.m: "If a region has fewer than this number of pixels, just drop it" (used by
# run_extract_regions_from_labels.m for the ground-truth regions)
NYU_MIN_PIXELS_PER_REGION = 10
# default seconds per per-stage CUB solve: a tree of S stages needs S solves per image
STAGE_CUB_TIME_LIMIT = 10.0


@dataclass(frozen=True)
class ScoreOptions:
    """Metric conventions (docs/metrics.md). ``None`` fields take the mode's default.

    Attributes
    ----------
    unpredicted
        Semantic and structure: ``"error"`` (default) counts unpredicted pixels/regions as
        wrong; ``"drop"`` skips them (NYU ``eval_seg.m``).
    coverage_convention
        ``"nyu"`` (mean of per-image coverage, unlabelled ignored) or ``"bsds"`` (pooled).
    support_missing
        ``"error"`` (default): labelled regions without a prediction count as wrong;
        ``"drop"``: NYU's Σcorrect / Σpredicted.
    widths
        Boundary-band widths for the extent task.
    min_region_pixels
        Region-size threshold of the ground-truth region numbering: regions with fewer pixels
        are dropped and the rest renumbered. ``None`` (default): 0 (every region), or, with
        ``nyu_compat``, 10, ECCV'12's ``consts.MIN_PIXELS_PER_REGION`` (``Consts.m``), which
        ``run_extract_regions_from_labels.m`` applies to build the ground-truth regions the
        support labels refer to. An explicit value overrides both (``region_min_pixels`` is
        the one in force, and the one a result records).
    structure_mapping
        ``name -> structure class`` overriding :func:`nyud.annotations.vocab.structure_class`.
    nyu_compat
        Reproduce the ECCV'12 evaluation code exactly: semantic ``eval_seg.m`` +
        ``normalize_conf_mat.m`` (only ``gt > 0 and pred > 0`` pixels; class mean over all K,
        absent classes 0), ground-truth regions of at least 10 pixels, support ``evaluate_support_predictions.m`` (duplicate rows counted,
        Σcorrect / Σpredicted) and ``get_ground_truth_support_relns.m`` (row order and repeats).
        Conflicts with an explicit ``unpredicted="error"`` or ``support_missing="error"``.
    cub_complete
        Tree task: complete cuts (eq. 5.11, default) or incomplete ones (at most one region per
        path).
    cub_time_limit
        Tree task: CP-SAT seconds per image (None = until proved optimal). A cut not proved
        optimal is counted apart, never averaged as the optimum.
    cub_stage_time_limit
        Tree task, CUB per merging stage (Figure 5.4; one solve per image and stage): CP-SAT
        seconds per solve, default :data:`STAGE_CUB_TIME_LIMIT` (``None`` = until proved
        optimal; ``cub_time_limit``, when given, applies here too). A stage cut not proved
        optimal is counted (``stage_cuts_not_optimal``) and its stage's mean reported as a lower
        bound (``tree_cub_lower_bound_by_stage``), never as the CUB.
    completion_fpr
        Completion task, score maps: also report the accuracy at this false-positive rate (the
        binary method's, thesis Table 8.1).
    chunk_size
        Frames per scoring task.
    """

    unpredicted: str | None = None
    coverage_convention: str = "nyu"
    support_missing: str | None = None
    widths: tuple[int, ...] = DEFAULT_WIDTHS
    min_region_pixels: int | None = None
    structure_mapping: dict[str, int] | None = None
    nyu_compat: bool = False
    cub_complete: bool = True
    cub_time_limit: float | None = None
    cub_stage_time_limit: float | None = None
    completion_fpr: float | None = None
    chunk_size: int = 64

    def __post_init__(self) -> None:
        for key in ("unpredicted", "support_missing"):
            value = getattr(self, key)
            if value is not None and value not in ("error", "drop"):
                raise UserError(f"{key} is 'error' or 'drop'", field=key, expected="error | drop",
                                got=value)
            if self.nyu_compat and value == "error":
                raise UserError("--nyu-compat drops unpredicted pixels and missing support "
                                "predictions, as the ECCV'12 code does", field=key,
                                expected="drop (or leave it unset)", got=value)
        if self.min_region_pixels is not None and self.min_region_pixels < 0:
            raise UserError("a region-size threshold is at least 0", field="min_region_pixels",
                            expected=">= 0", got=self.min_region_pixels)
        if self.coverage_convention not in ("nyu", "bsds"):
            raise UserError("unknown coverage convention", field="coverage_convention",
                            expected="nyu | bsds", got=self.coverage_convention)
        if self.completion_fpr is not None and not 0.0 <= self.completion_fpr <= 1.0:
            raise UserError("a false-positive rate is in [0, 1]", field="completion_fpr",
                            expected="0..1", got=self.completion_fpr)

    # the effective conventions ---------------------------------------------------------
    @property
    def region_min_pixels(self) -> int:
        """The ground-truth region-size threshold in force (see ``min_region_pixels``)."""
        if self.min_region_pixels is not None:
            return self.min_region_pixels
        return NYU_MIN_PIXELS_PER_REGION if self.nyu_compat else 0

    @property
    def stage_time_limit(self) -> float | None:
        """Seconds per per-stage CUB solve in force (see ``cub_stage_time_limit``)."""
        if self.cub_stage_time_limit is not None:
            return self.cub_stage_time_limit if self.cub_stage_time_limit > 0 else None
        return self.cub_time_limit if self.cub_time_limit is not None else STAGE_CUB_TIME_LIMIT

    @property
    def unpredicted_mode(self) -> str:
        return self.unpredicted or ("drop" if self.nyu_compat else "error")

    @property
    def support_missing_mode(self) -> str:
        return self.support_missing or ("drop" if self.nyu_compat else "error")

    @property
    def class_mean(self) -> str:
        """``"present"`` (classes in the ground truth scored) or ``"all"`` (NYU, all K)."""
        return "all" if self.nyu_compat else "present"

    @property
    def support_duplicates(self) -> str:
        return "count" if self.nyu_compat else "refuse"

    @property
    def transfer_order(self) -> str:
        return "nyu" if self.nyu_compat else "set"

    @classmethod
    def from_dict(cls, recorded: dict) -> ScoreOptions:
        """The options a result records (``to_dict``), to score again with the same conventions.

        Raises
        ------
        UserError
            A custom structure mapping (not recorded, so not reproducible) or unknown values.
        """
        if not isinstance(recorded, dict):
            raise UserError("a result's options are an object", field="options", got=type(recorded).__name__)
        if recorded.get("structure_mapping", "nyud.annotations.vocab") != "nyud.annotations.vocab":
            raise UserError("the result was scored with a custom structure mapping, which it does not "
                            "record: it cannot be re-scored", field="options.structure_mapping",
                            expected="nyud.annotations.vocab", got=recorded.get("structure_mapping"))
        nyu = bool(recorded.get("nyu_compat", False))
        kwargs = {"nyu_compat": nyu,
                  "coverage_convention": recorded.get("coverage_convention", "nyu"),
                  "min_region_pixels": int(recorded.get("min_region_pixels", 0)),
                  "cub_complete": bool(recorded.get("cub_complete", True)),
                  "cub_time_limit": recorded.get("cub_time_limit"),
                  # an older result without the key solved its stages with cub_time_limit
                  "cub_stage_time_limit": recorded.get("cub_stage_time_limit",
                                                       recorded.get("cub_time_limit")) or 0,
                  "completion_fpr": recorded.get("completion_fpr")}
        if not nyu:
            kwargs["unpredicted"] = recorded.get("unpredicted", "error")
            kwargs["support_missing"] = recorded.get("support_missing", "error")
        if "widths" in recorded:
            kwargs["widths"] = tuple(int(w) for w in recorded["widths"])
        return cls(**kwargs)

    def to_dict(self) -> dict:
        """The options as recorded in a result (``options``)."""
        return {"nyu_compat": self.nyu_compat, "unpredicted": self.unpredicted_mode,
                "class_mean": self.class_mean, "coverage_convention": self.coverage_convention,
                "support_missing": self.support_missing_mode,
                "support_duplicates": self.support_duplicates,
                "support_transfer": self.transfer_order, "widths": list(self.widths),
                "min_region_pixels": self.region_min_pixels,
                "structure_mapping": "custom" if self.structure_mapping else "nyud.annotations.vocab",
                "cub_complete": self.cub_complete, "cub_time_limit": self.cub_time_limit,
                "cub_stage_time_limit": self.stage_time_limit,
                "completion_fpr": self.completion_fpr}
