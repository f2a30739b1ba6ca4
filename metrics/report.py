"""Human-readable rendering of a result record (kept apart from computing it)."""

from __future__ import annotations

from nyud.metrics.structure import STRUCTURE_NAMES

_PERCENT = {
    "class_accuracy": "class accuracy (mean diagonal)",
    "pixel_accuracy": "pixel accuracy",
    "mean_iou": "mean IoU",
    "fw_iou": "frequency-weighted IoU",
    "weighted_coverage": "weighted coverage",
    "unweighted_coverage": "unweighted coverage",
    "support_type_agnostic": "support accuracy, type-agnostic",
    "support_type_aware": "support accuracy, type-aware",
    "structure_accuracy": "structure class accuracy (overall)",
    "structure_mean_class_accuracy": "structure class accuracy (mean class)",
}


def render_table(result: dict, *, max_classes: int = 40) -> str:
    """A plain-text summary: header, aggregate metrics in percent, per-class rows if small."""
    ds = result["dataset"]
    lines = [
        f"method   {result['method']}",
        f"task     {result['task']}",
        f"dataset  {ds['name']}@{ds['version']}  ({result['split_set']}/{result['split']}, "
        f"{result.get('frames_scored', len(result.get('per_image', {})))} frames)",
        "",
    ]
    metrics = result["metrics"]
    rows = [(label, metrics[key]) for key, label in _PERCENT.items() if key in metrics]
    width = max((len(label) for label, _ in rows), default=10)
    for label, value in rows:
        lines.append(f"  {label:<{width}}  {100 * value:6.2f}")
    counts = result.get("counts", {})
    if "support_labelled" in counts:
        lines.append(f"  {'labelled regions':<{width}}  {counts['support_labelled']:6d}")
    if "boundary_band_error" in metrics:
        lines.append("  boundary-band error by width (pixels):")
        for w, v in sorted(metrics["boundary_band_error"].items(), key=lambda kv: float(kv[0])):
            lines.append(f"    w = {w:>3}  {100 * v:6.2f} %")
    names = metrics.get("class_names")
    per_class = metrics.get("per_class_accuracy")
    if names and per_class and len(names) <= max_classes:
        iou = metrics.get("per_class_iou") or [None] * len(names)
        lines.append("")
        lines.append(f"  {'class':<20} {'accuracy':>9} {'IoU':>7}")
        for name, acc, j in zip(names, per_class, iou):
            lines.append(f"  {name[:20]:<20} {_pct(acc):>9} {_pct(j):>7}")
    if metrics.get("structure_per_class_accuracy"):
        lines.append("")
        for name, acc in zip(STRUCTURE_NAMES, metrics["structure_per_class_accuracy"]):
            lines.append(f"  {name:<10} {_pct(acc):>7}")
    return "\n".join(lines) + "\n"


def _pct(value) -> str:
    return "-" if value is None else f"{100 * value:.1f}"
