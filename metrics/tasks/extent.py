"""Task ``extent``: a binary support extent per pixel, boundary-band error (thesis 8.5.1).

Payload: one 16-bit PNG per frame, 1 = inside the extent, 0 = outside. The truth is the
dataset version's per-frame extent (``read_extent``).
"""

from __future__ import annotations

import numpy as np

from nyud.metrics.tasks.semantic import png_bytes
from nyud.metrics.tasks.spec import Column, FrameFile, FrameProblem, Payload, Task, TaskOutput

EXTENT_PNG = FrameFile("png", (".png",), "16-bit, 1 = inside the extent, 0 = outside")


class ExtentTask(Task):
    name = "extent"
    summary = "a binary support extent per pixel: boundary-band error (Figure 8.4)"
    order = 70
    headline = "boundary_band_error"
    higher_is_better = False
    result_keys = ("boundary_band_error",)
    curve_keys = frozenset({"boundary_band_error"})
    plots = ("boundary-band-error", "shapes-benchmark")
    columns = (Column("boundary_band_error", "Boundary-band error", higher_is_better=False),)

    def layout(self, ctx):
        return Payload(frame_files=(EXTENT_PNG,))

    def accumulator(self, ctx, options):
        from nyud.metrics.extent import BoundaryBandAccumulator

        return BoundaryBandAccumulator(options.widths)

    def score_frame(self, ctx, options, acc, frame):
        from nyud.metrics.extent import band_counts
        from nyud.metrics.submission import problem
        from nyud.metrics.tasks.readers import check_range

        reader = getattr(frame.ground_truth, "read_extent", None)
        truth = reader(frame.frame_id) if reader is not None else None
        if truth is None:
            raise FrameProblem([problem("the dataset has no extent ground truth for this frame",
                                        where=frame.frame_id)])
        prediction = frame.label_png("png")
        check_range(prediction, 0, 1, frame.members["png"], "extent value")
        errors, sizes = band_counts(prediction, np.asarray(truth), options.widths)
        acc.add(errors, sizes)
        return {"boundary_band_error": {str(w): (float(e / s) if s else None)
                                        for w, e, s in zip(options.widths, errors, sizes)}}

    def finish(self, ctx, options, acc):
        return TaskOutput(acc.compute(), {}, {})

    def encode(self, predictions, *, manifest):
        return {f"{fid}.png": png_bytes(p.labels) for fid, p in predictions.items()}


TASK = ExtentTask()
