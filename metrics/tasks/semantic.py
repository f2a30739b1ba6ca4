"""Task ``semantic``: a class label per pixel, scored in a declared class set (thesis 4.6).

Payload: one 16-bit PNG per frame (``<scene_id>/<stem>.png``), values ``1..K`` of the class set
named by the manifest's ``classes`` (:mod:`nyud.metrics.classsets`), 0 = unpredicted. The ground
truth is mapped to that set with one lookup table; the confusion matrix, class accuracy, pixel
accuracy and IoUs are :mod:`nyud.metrics.semantic`'s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.metrics.tasks.spec import Column, FrameFile, Payload, Task, TaskOutput

SEMANTIC_KEYS = ("class_accuracy", "pixel_accuracy", "mean_iou", "fw_iou")
PNG = FrameFile("png", (".png",), "16-bit class labels 1..K, 0 = unpredicted")


@dataclass(frozen=True)
class ClassesContext:
    """The declared class set of a submission (None when the manifest's is missing or bad)."""

    class_set: object = None


def declared_class_set(manifest: dict, names: tuple[str, ...], options, problems: list[str], *,
                       required: bool):
    """The manifest's ``classes`` resolved for this dataset (problems appended)."""
    from nyud.errors import ValidationError
    from nyud.metrics.classsets import CLASS_SETS, resolve_class_set
    from nyud.metrics.submission import problem

    value = manifest.get("classes")
    if value is None and not required:
        return None
    if not isinstance(value, str) or value not in CLASS_SETS:
        problems.append(problem("the class set of the labels must be declared" if value is None
                                else "unknown class set", where="manifest.json", field="classes",
                                expected=" | ".join(CLASS_SETS), got=value))
        return None
    try:
        return resolve_class_set(value, names, structure_mapping=options.structure_mapping)
    except ValidationError as exc:
        problems.append(problem(exc.message, where="manifest.json", field="classes",
                                expected=exc.expected, got=exc.got))
        return None


def semantic_columns() -> tuple[Column, ...]:
    return (Column("class_accuracy", "Class acc."), Column("pixel_accuracy", "Pixel acc."),
            Column("mean_iou", "Mean IoU"), Column("fw_iou", "FW IoU"))


class SemanticTask(Task):
    name = "semantic"
    summary = "a class label per pixel in a declared class set (Tables 4.1-4.4, 5.3)"
    order = 10
    headline = "class_accuracy"
    result_keys = SEMANTIC_KEYS + ("per_class_accuracy", "per_class_iou", "confusion",
                                   "unpredicted_pixels")
    fraction_keys = frozenset(SEMANTIC_KEYS)
    list_keys = frozenset({"per_class_accuracy", "per_class_iou", "unpredicted_pixels"})
    plots = ("per-class", "confusion", "semantic-summary")
    columns = semantic_columns()
    comparable_fields = ("class_set",)
    manifest_keys = {"classes": "the class set of the labels: nyu13 | nyu40 | inst20 | nyuv1 | "
                                "structure | vocabulary (required)"}

    def context(self, manifest, ground_truth, names, options, problems):
        return ClassesContext(declared_class_set(manifest, names, options, problems, required=True))

    def layout(self, ctx):
        return Payload(frame_files=(PNG,))

    def accumulator(self, ctx, options):
        from nyud.metrics.semantic import SemanticAccumulator

        k = ctx.class_set.num_classes if ctx.class_set is not None else 0
        return SemanticAccumulator(k, unpredicted=options.unpredicted_mode,
                                   class_mean=options.class_mean)

    def score_frame(self, ctx, options, acc, frame):
        prediction = frame.label_png("png")
        return score_labels(ctx.class_set, options, acc, prediction, frame.annotation.labels,
                            where=frame.members["png"])

    def finish(self, ctx, options, acc):
        return TaskOutput(acc.compute().to_dict(), {"images": acc.images},
                          class_set_fields(ctx.class_set))

    def encode(self, predictions, *, manifest):
        manifest.setdefault("classes", "vocabulary")
        return {f"{fid}.png": png_bytes(p.labels) for fid, p in predictions.items()}


def score_labels(class_set, options, acc, prediction: np.ndarray, labels: np.ndarray, *, where: str) -> dict:
    """Per-image semantic scores of a label image in ``class_set`` (added to ``acc``)."""
    from nyud.errors import ValidationError
    from nyud.metrics.semantic import scores_from_confusion
    from nyud.metrics.tasks.readers import check_range

    k = class_set.num_classes
    try:
        conf = class_set.confusion(prediction, labels)  # checks the range in its one pass
    except ValidationError as exc:
        if exc.field == "prediction":  # the listed problem, with the count of bad pixels
            check_range(prediction, 0, k, where, "label", meaning=f" (class set {class_set.name})")
        raise
    acc.add_confusion(conf)
    return scores_from_confusion(conf, options.unpredicted_mode,
                                 class_mean=options.class_mean).to_dict(with_confusion=False)


def class_set_fields(class_set) -> dict:
    return {"class_set": class_set.name, "class_names": list(class_set.names)}


def png_bytes(labels) -> bytes:
    import cv2

    ok, png = cv2.imencode(".png", np.asarray(labels, dtype=np.uint16))
    if not ok:  # pragma: no cover - OpenCV encodes any uint16 image
        raise RuntimeError("PNG encoding failed")
    return png.tobytes()


TASK = SemanticTask()
