"""The support baselines' cache keys; the cache itself is the shared :mod:`nyud.baselines.cache`.

Feature entries are keyed by :func:`feature_key`: the frame's content hash (every image and the
accelerometer, :func:`nyud.baselines.cache.frame_content_hash`), the region map, the feature
config and :data:`FEATURE_VERSION`; a frame's geometry pass by :func:`scene_key` (its content hash,
camera and geometry config, :data:`SCENE_VERSION`), shared by every region map. Training steps memoised on training frames are keyed by
:func:`text_key` over their frames' feature keys *and annotation content hashes*
(:func:`nyud.baselines.cache.annotation_content_hash`: labels drive the targets), their
settings and :data:`FEATURE_VERSION`. Entries are packed arrays + JSON, never pickles.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from nyud.baselines.cache import FeatureCache, cache_key, frame_content_hash

__all__ = ["FEATURE_VERSION", "SCENE_VERSION", "FeatureCache", "feature_key", "scene_key", "text_key"]

#: bump when :mod:`.features` (or a memoised training step) changes what it computes
FEATURE_VERSION = 8
#: bump when the geometry pass (:mod:`nyud.baselines.geometry.scene`) changes what it computes
SCENE_VERSION = 1


def feature_key(arrays: list[np.ndarray], params: dict, *, frame=None) -> str:
    """Key of a frame's features: ``frame``'s content hash (when given), the ``arrays`` (e.g.
    the region map) and ``params``."""
    frame_hash = frame_content_hash(frame) if frame is not None else ""
    return cache_key("support-features", code_version=FEATURE_VERSION, config=params,
                     frame=frame_hash, arrays=arrays)


def scene_key(params: dict, *, frame) -> str:
    """Key of a frame's geometry pass (a :class:`~nyud.baselines.geometry.scene.SceneRecord`):
    ``frame``'s content hash and ``params`` (camera, accelerometer, geometry config)."""
    return cache_key("support-scene", code_version=SCENE_VERSION, config=params, frame=frame_content_hash(frame))


def text_key(*parts) -> str:
    """A cache key from JSON-able parts (strings, numbers, lists, dicts) and the code version."""
    return hashlib.sha256(json.dumps([FEATURE_VERSION, *parts], sort_keys=True, default=str).encode()).hexdigest()

