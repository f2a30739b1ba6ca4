"""The global tree cut's per-frame training work kept on disk (``nyud baseline fit --cache DIR``).

Before its BCFW runs, :meth:`~nyud.baselines.segmentation.global_methods.GlobalTreeCut.fit`
computes, deterministically, (1-2) the learned parts of the features — the boundary classifier
and the CNN (or the SIFT codebook) — from every training frame, and (3) each frame's trees with
their features and surrogate targets. On the benchmark's 268 training frames that is ≈ 10 min on
2 workers (window counts and inputs 115 s, training 25 s, trees 441 s; session 9), and a fit
stopped during BCFW used to pay it again before continuing from its checkpoints. With a cache
(which ``nyud reproduce`` always passes) the work is stored as two kinds of
:class:`nyud.baselines.cache.FeatureCache` entries (packed arrays + JSON, never pickles):

- **learned parts** (:func:`learned_key`): the dataset version's content hash, the training frame
  ids, the camera, the feature kind and :func:`feature_settings`. Every global tree-cut method
  with the same features trains the same parts on the same frames, so they share the entry. The
  value carries a random ``token`` drawn when it was computed;
- **one frame's trees** (:func:`frame_key`): the content hash, the frame id, the camera, the tree
  kinds, the loss, :func:`feature_settings` and the learned parts' ``token``. A frame entry is
  thus only ever read with the very learned parts it was computed from (if the learned entry is
  lost and recomputed, its new token makes every frame entry miss).

A version's content hash covers every frame and annotation of it, so the ids name the inputs
exactly. A training set without a content hash (frames in memory, as in the tests) is not cached.
Reading an entry back gives the arrays that were written, bit for bit: the fit is the same with
or without the cache (tested).
"""

from __future__ import annotations

import hashlib
import secrets
from dataclasses import asdict
from pathlib import Path

#: bump when steps 1-3 of the fit change what they compute
CODE_VERSION = 1

#: settings read only after step 3 (BCFW, the ILP oracles, the slack-weight choice): not in keys
TRAINING_ONLY = ("slack_weights", "validation_fraction", "max_passes", "gap_tolerance", "warm_start",
                 "bcfw_batch", "ilp_node_limit", "ilp_deterministic_time", "ilp_time_limit")


def feature_settings(config, execution_keys) -> dict:
    """The settings steps 1-3 may read: all but the execution-only and :data:`TRAINING_ONLY` ones;
    a user's ONNX model (``cnn_model``) is named by its content's SHA-256 as well as its path (an
    unreadable one by its path alone: the fit then stops where it loads the model, with the
    loader's message naming the file)."""
    skip = set(execution_keys) | set(TRAINING_ONLY)
    settings = {k: v for k, v in asdict(config).items() if k not in skip}
    if settings.get("cnn_model"):
        try:
            settings["cnn_model_sha256"] = hashlib.sha256(Path(settings["cnn_model"]).read_bytes()).hexdigest()
        except OSError:
            settings["cnn_model_sha256"] = None
    return settings


def learned_key(content_hash: str, frame_ids, camera: str, features: str, settings: dict) -> str:
    """Key of the learned parts (steps 1-2) of a fit on ``frame_ids`` of one dataset version."""
    from nyud.baselines.cache import cache_key

    return cache_key("global-cut-learned", code_version=CODE_VERSION,
                     config={"dataset": content_hash, "frames": list(frame_ids), "camera": camera,
                             "features": features, "settings": settings})


def frame_key(content_hash: str, frame_id: str, camera: str, kinds, loss: str, features: str,
              settings: dict, token: str) -> str:
    """Key of one frame's step-3 result, computed with the learned parts of ``token``."""
    from nyud.baselines.cache import cache_key

    return cache_key("global-cut-frame", code_version=CODE_VERSION,
                     config={"dataset": content_hash, "frame": frame_id, "camera": camera, "kinds": list(kinds),
                             "loss": loss, "features": features, "settings": settings, "learned": token})


def new_token() -> str:
    """A fresh identity for learned parts just computed."""
    return secrets.token_hex(16)


class FitCache:
    """A fit's entries in ``cache`` for one training set (module docstring).

    :meth:`get_learned` / :meth:`put_learned` set the learned parts' ``token`` that the frame
    entries are keyed with, so call one of them before :meth:`get_frame` / :meth:`put_frame`.
    """

    def __init__(self, cache, content_hash: str, camera: str, features: str, settings: dict) -> None:
        self.cache = cache
        self.content_hash = content_hash
        self.camera = camera
        self.features = features
        self.settings = settings
        self.token: str | None = None

    def _learned_key(self, frame_ids) -> str:
        return learned_key(self.content_hash, frame_ids, self.camera, self.features, self.settings)

    def get_learned(self, frame_ids) -> dict | None:
        """The stored learned parts of a fit on ``frame_ids`` (with ``ids``, the annotated ones
        used), or None."""
        value = self.cache.get(self._learned_key(frame_ids))
        if not isinstance(value, dict) or not isinstance(value.get("token"), str) or "ids" not in value:
            return None
        self.token = value["token"]
        return value

    def put_learned(self, frame_ids, used_ids, state: dict) -> None:
        """Store the learned parts ``state`` of a fit on ``frame_ids`` (``used_ids``: the annotated
        ones), under a fresh token."""
        self.token = new_token()
        self.cache.put(self._learned_key(frame_ids), {**state, "ids": list(used_ids), "token": self.token})

    def _frame_key(self, frame_id: str, kinds, loss: str) -> str:
        if self.token is None:
            raise RuntimeError("FitCache: get_learned or put_learned first")
        return frame_key(self.content_hash, frame_id, self.camera, kinds, loss, self.features, self.settings,
                         self.token)

    def get_frame(self, frame_id: str, kinds, loss: str) -> dict | None:
        """A frame's stored step-3 result (``{"truth", "items"}``), or None."""
        value = self.cache.get(self._frame_key(frame_id, kinds, loss))
        return value if isinstance(value, dict) and "truth" in value and "items" in value else None

    def put_frame(self, frame_id: str, kinds, loss: str, value: dict) -> None:
        self.cache.put(self._frame_key(frame_id, kinds, loss), value)
