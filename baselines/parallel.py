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


def _extract(cls, config, cache_dir: str, load, frame_id: str, camera) -> str:
    from nyud.baselines.support.cache import FeatureCache
    from nyud.baselines.support.labels import region_truth

    model = cls(config)
    model.cache = FeatureCache(cache_dir)
    sample = load(frame_id)
    if sample.annotation is None:
        return frame_id
    truth = region_truth(sample.annotation)
    if truth.n_regions:
        model.features(sample.frame, camera, truth.regions)
    return frame_id


def precompute_features(model: Baseline, split: TrainingSet, *, workers: int = 2,
                        scheduler: str | None = None) -> int:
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
    """
    cache = getattr(model, "cache", None)
    if cache is None or cache.directory is None:
        raise UserError("parallel feature extraction needs a feature cache", field="--cache",
                        expected="a cache folder", got=None)
    if not hasattr(model, "features"):
        return 0
    import dask

    tasks = [dask.delayed(_extract)(type(model), model.config, str(cache.directory), split.load, fid, split.camera)
             for fid in split.frame_ids]
    if scheduler in (None, "processes", "threads", "sync"):
        done = dask.compute(*tasks, scheduler=scheduler or "processes", num_workers=max(1, workers))
    else:
        from dask.distributed import Client

        with Client(scheduler) as client:
            done = client.gather(client.compute(tasks))
    return len(done)
