"""Dataset statistics: what a dataset's frames contain, computed frame by frame and mergeable.

``nyud stats NAME@VERSION`` (docs/dataset-statistics.md) reports frames per scene and scene
type, pixels per class, labelled objects per image, the unlabelled share, the missing-depth
share and depth histogram, support relations by type and support-chain depth, and region sizes;
``--compare`` puts a folder or ``.tgz`` of real label maps (the 654 NYU V2 test maps) beside
them with the total-variation distance of the class distributions.

Modules: :mod:`~nyud.datastats.frame` (one frame's statistics, pure functions on arrays),
:mod:`~nyud.datastats.accumulator` (:class:`DatasetStatistics`: ``update / merge / compute``),
:mod:`~nyud.datastats.sources` (store versions, annotation folders, label-map folders and
archives), :mod:`~nyud.datastats.report` (text, JSON, figures, total-variation distance).
"""

from nyud.datastats.accumulator import DatasetStatistics
from nyud.datastats.frame import FrameStats, frame_statistics, support_chain_depths
from nyud.datastats.report import class_distribution, total_variation

__all__ = ["DatasetStatistics", "FrameStats", "class_distribution", "frame_statistics", "support_chain_depths",
           "total_variation"]
