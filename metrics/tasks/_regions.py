"""What the region tasks (``support``, ``structure``) share: the manifest's region source.

``"regions": "ground-truth"`` (default): ids of :func:`nyud.regions.region_map` of the frame's
ground truth. ``"segmentation"``: ids of the submission's own segmentation, one 16-bit PNG per
frame (thesis section 7.3.1, the "Segmentation" columns of Tables 7.3 and 7.4).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from nyud.metrics.tasks.spec import FrameFile, Payload, Task

REGION_SOURCES = ("ground-truth", "segmentation")
SEGMENTS_PNG = FrameFile("png", (".png",), "16-bit segment ids of the method's segmentation, 0 = none")


@dataclass(frozen=True)
class RegionsContext:
    regions: str = "ground-truth"

    @property
    def segmented(self) -> bool:
        return self.regions == "segmentation"


def regions_context(manifest: dict, problems: list[str]) -> RegionsContext:
    from nyud.metrics.submission import problem

    value = manifest.get("regions", "ground-truth")
    if value not in REGION_SOURCES:
        problems.append(problem("unknown region source", where="manifest.json", field="regions",
                                expected=" | ".join(REGION_SOURCES), got=value))
        return RegionsContext()
    return RegionsContext(value)


def frame_regions(ctx: RegionsContext, options, frame):
    """``(region image, valid ids)`` the frame's predictions refer to."""
    from nyud.metrics.tasks.readers import present_ids
    from nyud.regions import region_map

    if ctx.segmented:
        segments = frame.label_png("png")
        return segments, present_ids(segments)
    ann = frame.annotation
    regions, _ = region_map(ann.labels, ann.instances, options.region_min_pixels)
    return regions, range(1, int(regions.max()) + 1 if regions.size else 1)


def json_bytes(value) -> bytes:
    return (json.dumps(value, indent=None, sort_keys=True, separators=(",", ":")) + "\n").encode()


class RegionTask(Task):
    """Base of the region tasks: the manifest's region source and the payload layout (a JSON
    file, plus the method's segmentation PNGs when ``regions`` is ``"segmentation"``)."""

    comparable_fields = ("regions",)
    region_task = True
    manifest_keys = {"regions": "ground-truth (default) | segmentation"}
    #: the task's JSON payload file (set by each region task)
    json_file = ""

    def context(self, manifest, ground_truth, names, options, problems):
        return regions_context(manifest, problems)

    def layout(self, ctx):
        return Payload(frame_files=(SEGMENTS_PNG,) if ctx.segmented else (),
                       json_files=(self.json_file,))
