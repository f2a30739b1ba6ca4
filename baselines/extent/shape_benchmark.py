"""The synthetic shape benchmark of thesis section 8.5.1 (Figure 8.4).

Four in-painting methods (:mod:`nyud.baselines.extent.inpainting`) complete the 80 test images
of the 16-prototype shape set (:mod:`nyud.synth.shapes`); each method's parameters are chosen
on the 80 *training* images only, as the thesis did ("the ideal parameters for each algorithm
were fine tuned on the training set and then applied to the test set"): the grid value with the
lowest mean pooled boundary-band error over ``widths`` wins (ties: the first in grid order).
The score is the boundary-band error against band width (:mod:`nyud.metrics.extent`), pooled
over images. The thesis gives Figure 8.4 only as a plot, so there are no printed numbers to set
beside ours.

Images run in parallel on dask (:func:`nyud.parallel.run_jobs`); results are identical for
any number of workers (every method is deterministic).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from itertools import product
from pathlib import Path

import numpy as np

from nyud.baselines.extent.inpainting import (
    CCRFInpaintConfig,
    inpaint_ccrf,
    inpaint_graph_cut,
    inpaint_patch,
)
from nyud.metrics.extent import DEFAULT_WIDTHS, BoundaryBandAccumulator, band_counts

#: method -> parameter grid (ours; the thesis tuned but did not print its grids)
GRIDS: dict[str, dict[str, tuple]] = {
    "graph-cut-4": {"bias": (1e-6, 0.05, 0.15, 0.3)},
    "graph-cut-8": {"bias": (1e-6, 0.05, 0.15, 0.3)},
    "patch": {"patch": (5, 9, 13)},
    "ccrf": {"cap": (3.0, 6.0, 12.0), "bias": (1e-6, 0.15)},
}

#: a smaller grid for the demo's reduced protocol
DEMO_GRIDS: dict[str, dict[str, tuple]] = {
    "graph-cut-4": {"bias": (1e-6, 0.15)},
    "graph-cut-8": {"bias": (1e-6, 0.15)},
    "patch": {"patch": (9,)},
    "ccrf": {"cap": (6.0,), "bias": (1e-6, 0.15)},
}

LABELS = {"graph-cut-4": "Graph cut, 4-connected", "graph-cut-8": "Graph cut, 8-connected",
          "patch": "Patch-based in-painting (ours, Criminisi-style)", "ccrf": "CCRF"}


def _ccrf(observed: np.ndarray, **params) -> np.ndarray:
    return inpaint_ccrf(observed, CCRFInpaintConfig(**params)).labels


#: method name -> completion function ``f(observed, **params) -> bool (H, W)``
METHODS = {
    "graph-cut-4": partial(inpaint_graph_cut, connectivity=4),
    "graph-cut-8": partial(inpaint_graph_cut, connectivity=8),
    "patch": inpaint_patch,
    "ccrf": _ccrf,
}


def complete(method: str, observed: np.ndarray, params: dict) -> np.ndarray:
    """One method's binary completion of one ternary image."""
    return METHODS[method](observed, **params)


def _score_one(method: str, params: dict, observed: np.ndarray, truth: np.ndarray,
               widths: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    return band_counts(complete(method, observed, params), truth, widths)


@dataclass(frozen=True)
class MethodResult:
    method: str
    params: dict
    train_error: dict[int, float]   # at the chosen parameters
    test_error: dict[int, float]
    grid: list[dict]                # every grid point with its mean training error


def _pooled(counts: Sequence[tuple[np.ndarray, np.ndarray]], widths) -> dict[int, float]:
    acc = BoundaryBandAccumulator(widths)
    for errors, sizes in counts:
        acc.add(errors, sizes)
    return {int(w): (float(e / s) if s else float("nan")) for w, e, s in zip(widths, acc.errors, acc.sizes)}


def run_benchmark(images, *, grids: dict[str, dict[str, tuple]] = GRIDS,
                  widths: tuple[int, ...] = DEFAULT_WIDTHS, workers: int = 1,
                  scheduler: str | None = None) -> list[MethodResult]:
    """Tune every method on the training images, then score it on the test images."""
    from nyud.parallel import run_jobs

    train = [im for im in images if im.split == "train"]
    test = [im for im in images if im.split == "test"]
    # every method's tuning grid in one batch, then every method's test run in a second one:
    # two dask clusters per run, not two per method
    grid_points = {}
    jobs = []
    for method, grid in grids.items():
        names = list(grid)
        grid_points[method] = [dict(zip(names, values)) for values in product(*(grid[n] for n in names))]
        jobs += [(method, p, im.observed, im.truth, widths) for p in grid_points[method] for im in train]
    counts = run_jobs(_score_one, jobs, workers=workers, scheduler=scheduler, desc="tuning", key="tune")
    tuned, start = {}, 0
    for method, points in grid_points.items():
        scored = []
        for p in points:
            err = _pooled(counts[start:start + len(train)], widths)
            start += len(train)
            scored.append({"params": p, "mean_error": float(np.nanmean(list(err.values()))), "error": err})
        best = min(range(len(points)), key=lambda k: (scored[k]["mean_error"], k))
        tuned[method] = (points[best], scored[best]["error"], scored)
    test_jobs = [(method, params, im.observed, im.truth, widths)
                 for method, (params, _, _) in tuned.items() for im in test]
    test_counts = run_jobs(_score_one, test_jobs, workers=workers, scheduler=scheduler, desc="test", key="test")
    results = []
    for k, (method, (params, train_error, scored)) in enumerate(tuned.items()):
        results.append(MethodResult(method, params, train_error,
                                    _pooled(test_counts[k * len(test):(k + 1) * len(test)], widths),
                                    [{"params": s["params"], "mean_error": s["mean_error"]} for s in scored]))
    return results


def write_report(results: list[MethodResult], out: Path, *, protocol: str, images: int) -> None:
    """``figure-8.4.json``, ``figure-8.4.md`` and ``figure-8.4.png`` in ``out``."""
    from nyud.io import atomic_write_bytes

    widths = sorted(results[0].test_error)
    payload = {"schema": "nyud.figure-8.4/1", "protocol": protocol, "images": images,
               "thesis": "Figure 8.4 is printed only as a plot: no numbers to compare",
               "methods": [{"method": r.method, "label": LABELS[r.method], "params": r.params,
                            "train_boundary_band_error": {str(w): r.train_error[w] for w in widths},
                            "boundary_band_error": {str(w): r.test_error[w] for w in widths},
                            "grid": r.grid} for r in results]}
    atomic_write_bytes(out / "figure-8.4.json", json.dumps(payload, indent=1).encode())
    head = "| method | parameters (chosen on train) | " + " | ".join(f"band {w} px" for w in widths) + " |"
    n_test = images // 2
    lines = [f"# Figure 8.4: boundary-band error (%) on the {n_test} test shapes ({protocol})", "",
             head, "|" + "---|" * (len(widths) + 2)]
    for r in results:
        cells = " | ".join(f"{100 * r.test_error[w]:.1f}" for w in widths)
        params = ", ".join(f"{k}={v:g}" for k, v in r.params.items())
        lines.append(f"| {LABELS[r.method]} | {params} | {cells} |")
    lines += ["", "Reported in the thesis: Figure 8.4 is given only as a plot (no printed values).",
              "Parameters were tuned on the training shapes only; lower is better."]
    atomic_write_bytes(out / "figure-8.4.md", ("\n".join(lines) + "\n").encode())
    _plot(results, out / "figure-8.4.png")


def _plot(results: list[MethodResult], path: Path) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nyud.io import atomic_write_bytes

    fig, ax = plt.subplots(figsize=(6.4, 4.2), layout="constrained")
    for r in results:
        widths = sorted(r.test_error)
        ax.plot(widths, [100 * r.test_error[w] for w in widths], marker="o", label=LABELS[r.method])
    ax.set_xlabel("width of the evaluation band (pixels)")
    ax.set_ylabel("pixel error in the band (%)")
    ax.set_title("Figure 8.4 (ours): completion error on the test shapes")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.legend(loc="best", fontsize="small")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
