"""Parallel per-frame feature extraction with dask.

Feature extraction is the expensive, embarrassingly parallel part of training and predicting
the support baselines. :func:`precompute_features` fills a model's on-disk feature cache for
every annotated frame of a split on a dask scheduler (local processes by default, or a
``dask.distributed`` scheduler address); the sequential fit/predict that follows then reads
every frame's features from the cache, so results are identical to a sequential run.
"""

from __future__ import annotations

from nyud.baselines.interface import Baseline, TrainingSet
from nyud.errors import UserError


def _extract(cls, config, cache_dir: str, load, frame_id: str, camera, segments=None, transfer: bool = False) -> str:
    from nyud.baselines.support.cache import FeatureCache
    from nyud.baselines.support.labels import region_truth, segment_truth

    model = cls(config)
    model.cache = FeatureCache(cache_dir)
    sample = load(frame_id)
    if segments is not None and not transfer:
        regions = segments                                  # predicting on a segmentation
    else:
        if sample.annotation is None:
            return frame_id
        # the regions training reads: ground truth, or the segments with it transferred
        truth = region_truth(sample.annotation) if segments is None else segment_truth(sample.annotation, segments)
        regions = truth.regions if truth.n_regions else None
    if regions is not None:
        model.features(sample.frame, camera, regions)
    return frame_id


def precompute_features(model: Baseline, split: TrainingSet, *, workers: int = 2,
                        scheduler: str | None = None, segments: dict | None = None,
                        transfer: bool = False) -> int:
    """Compute and cache the features of every frame of ``split``; returns the frames done.

    Parameters
    ----------
    model
        A support-family baseline with a feature cache (``model.cache`` with a directory).
    workers
        Local worker processes (ignored with a distributed ``scheduler``).
    scheduler
        ``None``/``"processes"`` (local processes), ``"threads"``, ``"sync"``, or the address of a
        ``dask.distributed`` scheduler (``tcp://host:8786``).
    segments, transfer
        ``None``: each frame's ground-truth regions. ``{frame_id: segment map}``: a
        segmentation's regions, as predicting on it reads them (``transfer=False``) or as
        training on it does (``transfer=True``: the segments with the ground truth transferred,
        :func:`~nyud.baselines.support.labels.segment_truth`), so the sequential pass that
        follows finds every frame cached.
    """
    cache = getattr(model, "cache", None)
    if cache is None or cache.directory is None:
        raise UserError("parallel feature extraction needs a feature cache", field="--cache",
                        expected="a cache folder", got=None)
    if not hasattr(model, "features"):
        return 0
    import dask

    tasks = [dask.delayed(_extract)(type(model), model.config, str(cache.directory), split.load, fid, split.camera,
                                    None if segments is None else segments[fid], transfer)
             for fid in split.frame_ids if segments is None or fid in segments]
    if scheduler in (None, "processes", "threads", "sync"):
        done = dask.compute(*tasks, scheduler=scheduler or "processes", num_workers=max(1, workers))
    else:
        from dask.distributed import Client

        with Client(scheduler) as client:
            done = client.gather(client.compute(tasks))
    return len(done)
