"""The shared feature cache: the key derivation is the thing under test (every input changes
it), entries are never pickles, and any unreadable entry is recomputed."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

from nyud.baselines.cache import (
    FeatureCache,
    annotation_content_hash,
    cache_key,
    frame_content_hash,
)
from nyud.records import Annotation, Frame, SupportRelation, SupportType


def make_frame(**changes) -> Frame:
    rng = np.random.default_rng(0)
    base = dict(rgb=rng.integers(0, 255, (6, 8, 3), dtype=np.uint8),
                depth=rng.uniform(1, 3, (6, 8)).astype(np.float32), frame_id="room_0001/d-1.5-1",
                scene_id="room_0001", scene_type="room")
    base.update(changes)
    return Frame(**base)


def make_annotation(**changes) -> Annotation:
    labels = np.zeros((6, 8), np.uint16)
    labels[:3] = 1
    labels[3:] = 2
    base = dict(labels=labels, instances=(labels > 0).astype(np.uint16), names=("wall", "floor"),
                support=(SupportRelation((1, 1), (2, 1), SupportType.FROM_BEHIND),),
                frame_id="room_0001/d-1.5-1")
    base.update(changes)
    return Annotation(**base)


def test_frame_hash_covers_every_image_and_the_accelerometer():
    from nyud.records import AccelSample as Accel

    frame = make_frame()
    h = frame_content_hash(frame)
    assert h == frame_content_hash(make_frame())  # deterministic
    rgb = frame.rgb.copy()
    rgb[0, 0, 0] ^= 1
    depth = frame.depth.copy()
    depth[1, 1] += 1e-3
    variants = [make_frame(rgb=rgb), make_frame(depth=depth),
                make_frame(filled_depth=frame.depth.copy()),
                make_frame(raw_depth=np.zeros((6, 8), np.uint16)),
                make_frame(accel=Accel(0, 819, 0)), make_frame(frame_id="room_0001/d-2.5-2")]
    hashes = [frame_content_hash(v) for v in variants]
    assert h not in hashes and len(set(hashes)) == len(hashes)


def test_annotation_hash_covers_labels_instances_names_and_support():
    a = make_annotation()
    h = annotation_content_hash(a)
    labels = a.labels.copy()
    labels[0, 0] = 2
    instances = a.instances.copy()
    instances[0, :] = 2
    variants = [make_annotation(labels=labels), make_annotation(instances=instances),
                make_annotation(names=("wall", "floor mat")),
                make_annotation(support=(SupportRelation((1, 1), None, SupportType.FROM_BEHIND),)),
                make_annotation(support=(SupportRelation((1, 1), (2, 1), SupportType.FROM_BELOW),)),
                make_annotation(support=())]
    hashes = [annotation_content_hash(v) for v in variants]
    assert h not in hashes and len(set(hashes)) == len(hashes)


def test_cache_key_changes_with_every_input():
    base = dict(code_version=1, config={"a": 1}, frame="f", annotation="g", inputs=["k"],
                arrays=[np.zeros(3)])
    key = cache_key("x", **base)
    changed = [cache_key("y", **base)]
    for field, value in (("code_version", 2), ("config", {"a": 2}), ("frame", "f2"),
                         ("annotation", "g2"), ("inputs", ["k2"]), ("arrays", [np.ones(3)])):
        changed.append(cache_key("x", **{**base, field: value}))
    assert key not in changed and len(set(changed)) == len(changed)
    assert cache_key("x", **base) == key


def test_support_keys_cover_frame_regions_config_and_annotations():
    from nyud.baselines.support.cache import FEATURE_VERSION, feature_key, text_key
    from nyud.baselines.support.labels import region_truth

    frame = make_frame()
    regions = np.ones((6, 8), np.int32)
    k = feature_key([regions], {"sift_step": 8}, frame=frame)
    assert k != feature_key([regions * 2], {"sift_step": 8}, frame=frame)
    assert k != feature_key([regions], {"sift_step": 4}, frame=frame)
    filled = make_frame(filled_depth=frame.depth + 1)
    assert k != feature_key([regions], {"sift_step": 8}, frame=filled)
    # training memo keys: the annotation's content enters through RegionTruth.source_hash
    a, b = region_truth(make_annotation()), region_truth(make_annotation(names=("wall", "bed")))
    assert a.source_hash and a.source_hash != b.source_hash
    assert text_key("codebook", [[k, a.source_hash]], {}) != text_key("codebook", [[k, b.source_hash]], {})
    assert FEATURE_VERSION >= 5


@dataclasses.dataclass
class _Unknown:
    x: int = 1


def test_entries_are_packed_not_pickled_and_bad_entries_are_recomputed(tmp_path):
    from nyud.baselines.features.sift import SiftCodebook

    cache = FeatureCache(tmp_path)
    key = cache_key("codebook", code_version=1)
    book = SiftCodebook(atoms=np.eye(4, dtype=np.float32), nonzero=2)
    calls = []

    def compute():
        calls.append(1)
        return book

    first = cache.memo(key, compute)
    again = cache.memo(key, compute)
    assert len(calls) == 1 and np.array_equal(again.atoms, first.atoms) and cache.hits == 1
    path = cache._path(key)
    assert path.suffix == ".npz" and path.read_bytes()[:2] == b"PK"
    # garbage, a pickle, a truncated entry, an entry copied under another key: all recomputed
    other = cache_key("codebook", code_version=2)
    for damage in (b"garbage", pickle.dumps(book), path.read_bytes()[:50]):
        path.write_bytes(damage)
        assert cache.get(key) is None
    cache.put(other, book)
    path.write_bytes(cache._path(other).read_bytes())
    assert cache.get(key) is None
    assert cache.memo(key, compute) is book and len(calls) == 2
    with pytest.raises(TypeError):
        cache.put(key, _Unknown())  # a non-nyud dataclass cannot be stored without pickle
