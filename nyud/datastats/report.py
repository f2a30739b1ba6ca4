"""Reports of dataset statistics: class distributions, total-variation distance, text, JSON, figures."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from nyud.datastats.accumulator import DatasetStatistics

#: NYU V2 figures reported in the thesis (ch. 3): 35,064 objects in 1,449 labelled images
THESIS_OBJECTS_PER_IMAGE = 35064 / 1449


def class_distribution(stats: DatasetStatistics) -> np.ndarray:
    """Share of each class among the labelled pixels (unlabelled pixels excluded), sums to 1."""
    counts = stats.class_pixels[1:].astype(np.float64)
    total = counts.sum()
    return counts / total if total else counts


def total_variation(p: np.ndarray, q: np.ndarray) -> float:
    """Total-variation distance ``1/2 sum_k |p_k - q_k|`` of two distributions (0 = equal, 1 = disjoint).

    >>> total_variation(np.array([0.5, 0.5, 0.0]), np.array([0.25, 0.25, 0.5]))
    0.5
    """
    p, q = np.asarray(p, np.float64), np.asarray(q, np.float64)
    if p.shape != q.shape:
        raise ValueError(f"distributions of different lengths {p.shape} and {q.shape}")
    return float(0.5 * np.abs(p - q).sum())


def comparison(stats: DatasetStatistics, reference: DatasetStatistics) -> dict:
    """Side-by-side class shares, unlabelled shares and their total-variation distance."""
    if stats.class_names != reference.class_names:
        raise ValueError("statistics of different class sets")
    p, q = class_distribution(stats), class_distribution(reference)
    ref_total = int(reference.class_pixels.sum())
    return {"class_names": list(stats.class_names), "class_share": p.tolist(), "reference_class_share": q.tolist(),
            "total_variation": total_variation(p, q),
            "unlabelled_share": stats.compute()["unlabelled_share"],
            "reference_unlabelled_share": reference.class_pixels[0] / ref_total if ref_total else None,
            "reference_frames": reference.frames,
            "classes_missing": [n for n, c in zip(stats.class_names, stats.class_frames[1:]) if c == 0]}


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f} %"


def format_text(summary: dict, compare: dict | None = None, *, title: str = "") -> str:
    """A plain-text report of :meth:`DatasetStatistics.compute` (and a comparison)."""
    lines = [title] if title else []
    lines.append(f"frames: {summary['frames']} ({summary['labelled_frames']} labelled) in {summary['scenes']} scenes"
                 + (f", {summary['frames_per_scene']['mean']:.2f} frames per scene" if summary["scenes"] else ""))
    if summary["scene_types"]:
        lines.append("scene types: " + ", ".join(f"{t} {v['scenes']} scenes / {v['frames']} frames"
                                                 for t, v in summary["scene_types"].items()))
    obj = summary["objects_per_image"]
    if obj:
        lines.append(f"labelled objects per image: mean {obj['mean']:.1f}, median {obj['median']:.1f}, "
                     f"range {obj['min']}..{obj['max']} (NYU V2: {THESIS_OBJECTS_PER_IMAGE:.1f} mean, "
                     "reported in the thesis)")
    lines.append(f"unlabelled pixels: {_pct(summary['unlabelled_share'])}"
                 + (f" (reference {_pct(compare['reference_unlabelled_share'])})" if compare else ""))
    if summary["depth"]:
        d = summary["depth"]
        hist = np.asarray(d["histogram"], np.float64)
        edges = np.asarray(d["bins"])
        cdf = np.cumsum(hist) / max(hist.sum(), 1)
        med = float(edges[np.searchsorted(cdf, 0.5) + 1]) if hist.sum() else float("nan")
        lines.append(f"missing depth: {_pct(d['missing_share'])}; median measured depth <= {med:.2f} m")
    s = summary["support"]
    if s:
        chain = s["max_chain_per_frame"]
        lines.append(f"support relations: {s['relations']} in {s['frames']} frames (from below {s['from_below']}, "
                     f"from behind {s['from_behind']}, hidden supporter {s['hidden_supporter']}); frames whose "
                     f"longest chain is >= 3 deep: {s['frames_with_chain_3']}/{s['frames']}; "
                     f"longest chain per frame: " + " ".join(f"{d}:{n}" for d, n in enumerate(chain) if n))
    rs = summary["region_sizes"]
    if sum(rs["counts"]):
        lines.append("region sizes (px): " + " ".join(f">={b}:{n}" for b, n in zip(rs["bins"], rs["counts"]) if n))
    header = f"{'class':<14}{'pixels':>10}{'frames':>8}"
    if compare:
        header += f"{'reference':>11}{'|diff|':>8}"
    lines += ["", "labelled-pixel share per class", header]
    for k, name in enumerate(summary["class_names"]):
        row = f"{name:<14}{_pct(summary['class_share'][k]):>10}{summary['class_frames'][k]:>8}"
        if compare:
            ref = compare["reference_class_share"][k]
            row += f"{_pct(ref):>11}{100 * abs(summary['class_share'][k] - ref):>7.1f}"
        lines.append(row)
    if compare:
        lines.append(f"total-variation distance of the class distributions: {compare['total_variation']:.3f} "
                     f"(reference: {compare['reference_frames']} label maps)")
        if compare["classes_missing"]:
            lines.append("classes absent from every frame: " + ", ".join(compare["classes_missing"]))
    return "\n".join(lines)


def write_report(out: str | Path, summary: dict, compare: dict | None, *, meta: dict) -> list[Path]:
    """``OUT/stats.json`` and the figures (PNG) of one dataset's statistics; returns the files."""
    from nyud.io import atomic_write_text

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    payload = {"schema": "nyud.stats/1", **meta, "statistics": summary, "compare": compare}
    atomic_write_text(out / "stats.json", json.dumps(payload, indent=1, default=float) + "\n")
    return [out / "stats.json", *write_figures(out, summary, compare)]


def write_figures(out: Path, summary: dict, compare: dict | None) -> list[Path]:
    """Class shares (beside the reference), objects per image, depth histogram, support chains."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nyud.io import atomic_write_bytes

    files = []

    def save(fig, name):
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=90)
        plt.close(fig)
        atomic_write_bytes(out / name, buf.getvalue())
        files.append(out / name)

    names = summary["class_names"]
    fig, ax = plt.subplots(figsize=(max(6, 0.45 * len(names) + 2), 3.6), constrained_layout=True)
    x = np.arange(len(names))
    width = 0.4 if compare else 0.8
    ax.bar(x - (width / 2 if compare else 0), np.asarray(summary["class_share"]) * 100, width, label="this dataset")
    if compare:
        ax.bar(x + width / 2, np.asarray(compare["reference_class_share"]) * 100, width,
               label=f"reference ({compare['reference_frames']} maps)")
        ax.set_title(f"labelled pixels per class (total-variation distance {compare['total_variation']:.3f})")
    else:
        ax.set_title("labelled pixels per class")
    ax.set_xticks(x, names, rotation=60, ha="right", fontsize=8)
    ax.set_ylabel("% of labelled pixels")
    ax.legend(fontsize=8)
    save(fig, "class-share.png")
    if summary["objects_per_image"]:
        hist = summary["objects_per_image"]["histogram"]
        fig, ax = plt.subplots(figsize=(6, 3.2), constrained_layout=True)
        ax.bar([int(k) for k in hist], list(hist.values()), 1.0)
        ax.axvline(THESIS_OBJECTS_PER_IMAGE, color="k", ls="--", lw=1,
                   label=f"NYU V2 mean {THESIS_OBJECTS_PER_IMAGE:.1f} (reported in the thesis)")
        ax.set_xlabel("labelled objects in the image")
        ax.set_ylabel("frames")
        ax.set_title(f"objects per image (mean {summary['objects_per_image']['mean']:.1f})")
        ax.legend(fontsize=8)
        save(fig, "objects-per-image.png")
    if summary["depth"]:
        d = summary["depth"]
        fig, ax = plt.subplots(figsize=(6, 3.2), constrained_layout=True)
        edges = np.asarray(d["bins"])
        hist = np.asarray(d["histogram"], np.float64)
        ax.bar(edges[:-1], hist / max(hist.sum(), 1) * 100, np.diff(edges), align="edge")
        ax.set_xlabel("measured depth (m)")
        ax.set_ylabel("% of measured pixels")
        ax.set_title(f"depth histogram ({100 * d['missing_share']:.1f} % missing)")
        save(fig, "depth-histogram.png")
    if summary["support"]:
        s = summary["support"]
        fig, ax = plt.subplots(figsize=(5, 3.2), constrained_layout=True)
        ax.bar(np.arange(len(s["max_chain_per_frame"])), s["max_chain_per_frame"])
        ax.set_xlabel("longest support chain in the frame")
        ax.set_ylabel("frames")
        ax.set_title("support-chain depth")
        save(fig, "support-chains.png")
    rs = summary["region_sizes"]
    if sum(rs["counts"]):
        fig, ax = plt.subplots(figsize=(6, 3.2), constrained_layout=True)
        ax.bar(np.arange(len(rs["counts"])), rs["counts"])
        ax.set_xticks(np.arange(len(rs["counts"])), [f">={b}" for b in rs["bins"]], rotation=45, fontsize=8)
        ax.set_xlabel("region size (pixels)")
        ax.set_ylabel("regions")
        ax.set_title("region sizes")
        save(fig, "region-sizes.png")
    return files
