"""Thesis chapter 4 (baselines/semantic): descriptors and eq. 4.3 against direct computations, the
priors' normalisation and room boundary, eta per variant against eq. 4.5, the arrays-only
appearance network, and end to end: depth-using models beat RGB-only where depth separates."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from nyud.baselines.features.grid import grid_points, superpixel_descriptors
from nyud.baselines.features.spin import SpinConfig, spin_images
from nyud.baselines.inference.potts import grid_edges
from nyud.baselines.semantic import priors
from nyud.baselines.semantic.appearance import AppearanceMLP, MLPConfig
from nyud.baselines.semantic.descriptors import combine, depth_image
from nyud.baselines.semantic.potentials import EdgeInputs, TransitionConfig, edge_weights


# -- descriptors ------------------------------------------------------------------------------------
def test_spin_images_match_a_per_point_loop():
    rng = np.random.default_rng(0)
    h, w = 24, 28
    points = rng.uniform(-0.3, 0.3, (h, w, 3)).astype(np.float32)
    points[3, 4] = np.nan
    normals = rng.normal(size=(h, w, 3))
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    centres = np.array([[12, 14], [5, 6], [20, 25]])
    cfg = SpinConfig(radius=0.25, radius_bins=4, depth_bins=5, patch=10, sample=2)
    got = spin_images(points, normals, centres, cfg)
    for k, (r, c) in enumerate(centres):
        p, n = points[r, c].astype(float), normals[r, c]
        hist = np.zeros((4, 5))
        for dr in range(-5, 5, 2):
            for dc in range(-5, 5, 2):
                x = points[min(max(r + dr, 0), h - 1), min(max(c + dc, 0), w - 1)].astype(float)
                if not np.all(np.isfinite(x)):
                    continue
                beta = float(n @ (x - p))
                alpha = math.sqrt(max(float((x - p) @ (x - p)) - beta ** 2, 0.0))
                i, j = math.floor(alpha / 0.25 * 4), math.floor((beta + 0.25) / 0.5 * 5)
                if 0 <= i < 4 and 0 <= j < 5:
                    hist[i, j] += 1
        assert np.allclose(got[k], hist.ravel() / hist.sum(), atol=1e-6)


def test_superpixel_descriptors_match_eq_4_3_directly():
    rng = np.random.default_rng(1)
    superpixels = np.zeros((30, 40), int)
    superpixels[:, 20:] = 1
    superpixels[:15, :20] = 2
    superpixels[0:2, 38:40] = 3  # holds no grid point: takes the nearest point's codes
    points = grid_points((30, 40), stride=5, patch=10)
    codes = rng.normal(size=(len(points), 6))
    got = superpixel_descriptors(codes, points, superpixels)
    for s in range(3):
        inside = [k for k, (r, c) in enumerate(points) if superpixels[r, c] == s]
        total = np.abs(codes[inside]).sum(axis=0)
        assert np.allclose(got[s], total / total.sum())
        assert got[s].sum() == pytest.approx(1.0)
    centroid = np.argwhere(superpixels == 3).mean(axis=0)
    nearest = np.argmin(((points - centroid) ** 2).sum(axis=1))
    assert np.allclose(got[3], np.abs(codes[nearest]) / np.abs(codes[nearest]).sum())


def test_grid_and_depth_image():
    pts = grid_points((480, 640))
    assert pts.min() == 20 and pts[:, 0].max() <= 460 and pts[:, 1].max() <= 620
    assert np.all(np.diff(np.unique(pts[:, 0])) == 10) and len(pts) == 45 * 61
    d = np.array([[1.0, 2.0], [np.nan, 3.0]], np.float32)
    assert depth_image(d).tolist() == [[0, 128], [0, 255]]  # (d - 1) / 2 -> 0, 0.5, 1; hole -> 0
    both = combine("rgbd-sift", {"rgb_sift": np.array([[3.0, 4.0]]), "depth_sift": np.array([[0.0, 2.0]])})
    assert np.allclose(both, [[0.6, 0.8, 0.0, 1.0]])


# -- priors -----------------------------------------------------------------------------------------
def test_2d_prior_sums_to_one_over_c_per_class():
    rng = np.random.default_rng(2)
    labels = [rng.integers(0, 4, (20, 30)) for _ in range(3)]  # class 4 of 5 never appears
    prior = priors.fit_prior2d(labels, 5)
    assert prior.shape == (5, 20, 30)
    assert np.allclose(prior.reshape(5, -1).sum(axis=1), 1 / 5)
    assert np.allclose(prior[4], 1 / (5 * 600))
    resized = priors.lookup_prior2d(prior, (10, 15))
    assert np.allclose(resized.reshape(-1, 5).sum(axis=0), 1 / 5)


def test_3d_priors_sum_to_one_over_c_per_class():
    rng = np.random.default_rng(3)
    for relative in (True, False):
        cfg = priors.Prior3DConfig(relative=relative)
        bins = [rng.integers(-1, int(np.prod(cfg.shape)), (10, 12)) for _ in range(2)]
        labels = [rng.integers(0, 3, (10, 12)) for _ in range(2)]
        prior = priors.fit_prior3d(zip(bins, labels), 3, cfg)
        assert prior.shape == (3,) + cfg.shape
        assert np.allclose(prior.reshape(3, -1).sum(axis=1), 1 / 3)
        looked = priors.lookup_prior3d(prior, bins[0])
        assert np.allclose(looked[bins[0] < 0], 1 / prior.size)


def test_column_max_room_boundary_on_a_hand_made_depth_map():
    distance = np.array([[4.0, 2.0, np.nan],
                         [2.0, 1.0, np.nan],
                         [1.0, 3.0, np.nan]])
    z = priors.column_relative_depth(distance)
    assert np.allclose(z[:, 0], [1.0, 0.5, 0.25]) and np.allclose(z[:, 1], [2 / 3, 1 / 3, 1.0])
    assert np.all(np.isnan(z[:, 2]))


def test_room_coordinates_of_a_level_camera():
    points = np.array([[[1.0, -0.5, 1.0], [0.0, 1.2, 2.0]]], np.float32)  # x right, y down, z forward
    rc = priors.room_coordinates(points, np.eye(3))
    assert np.allclose(rc.height, [[0.5, -1.2]])
    assert np.allclose(rc.angle, [[np.pi / 4, 0.0]])
    assert np.allclose(rc.range, [[np.sqrt(2), 2.0]])
    assert np.allclose(rc.relative_depth, [[1.0, 1.0]])
    # binning: z~ = 1 lands in the last (finest) bin, heights beyond the edges in the outer bins
    cfg = priors.Prior3DConfig()
    b = priors.bin_index(rc, cfg)
    nh, na, nd = cfg.shape
    hb, rest = np.divmod(b[0, 1], na * nd)
    assert rest % nd == nd - 1 and hb == int(np.searchsorted(cfg.height_edges, -1.2) - 1)


# -- transition potentials --------------------------------------------------------------------------
def _eta(g, alpha, t, eta0=100.0):
    return eta0 * math.exp(-alpha * max(g - t, 0.0))


@pytest.mark.parametrize("connectivity", [4, 8])
def test_eta_per_variant_against_eq_4_5(connectivity):
    grey = np.array([[0.0, 0.02, 0.5], [0.1, 0.1, 0.9]])
    depth = np.array([[1.0, 1.05, 1.5], [2.0, 1.0, np.nan]])
    sp = np.array([[0, 0, 1], [0, 2, 1]])
    edges = grid_edges((2, 3), connectivity=connectivity)
    cfg = TransitionConfig(connectivity=connectivity)
    x = EdgeInputs(intensity=grey, depth=depth, superpixels=sp)
    g, d, s = grey.ravel(), depth.ravel(), sp.ravel()
    for variant in ("none", "rgb", "depth", "rgb-depth", "sp", "sp-rgb", "sp-depth"):
        got = edge_weights(variant, x, cfg)
        for e, (i, j) in enumerate(edges):
            di = abs(d[i] - d[j]) if np.isfinite(d[i] - d[j]) else 0.0
            cut = float(s[i] != s[j])
            want = {"none": 1.0, "rgb": _eta(abs(g[i] - g[j]), 40, 0.04), "depth": _eta(di, 30, 0.1),
                    "rgb-depth": 0.8 * _eta(abs(g[i] - g[j]), 40, 0.04) + 0.2 * _eta(di, 30, 0.1),
                    "sp": 1.0 if cut else 100.0, "sp-rgb": _eta(abs(g[i] - g[j]) * cut, 40, 0.04),
                    "sp-depth": _eta(di * cut, 30, 0.1)}[variant]
            ri, ci = divmod(int(i), 3)
            rj, cj = divmod(int(j), 3)
            if ri != rj and ci != cj:
                want /= math.sqrt(2)
            assert got[e] == pytest.approx(want), (variant, i, j)


# -- appearance -------------------------------------------------------------------------------------
def test_appearance_forward_pass_equals_scikit_learn():
    from sklearn.neural_network import MLPClassifier

    rng = np.random.default_rng(4)
    x = rng.normal(size=(80, 6)).astype(np.float32)
    y = np.where(x[:, 0] > 0.5, 3, np.where(x[:, 1] > 0, 1, 5))
    cfg = MLPConfig(hidden=16, max_iter=50)
    model = AppearanceMLP(6, cfg).fit(x, y)
    ref = MLPClassifier(hidden_layer_sizes=(16,), max_iter=50, random_state=0, tol=1e-4, n_iter_no_change=10,
                        batch_size=80, learning_rate_init=1e-3, alpha=1e-4)
    with pytest.warns(Warning):  # ConvergenceWarning on 50 epochs
        ref.fit(x, y)
    p = model.predict_proba(x)
    assert np.allclose(p[:, [0, 2, 4]], ref.predict_proba(x), atol=1e-6)
    assert np.all(p[:, [1, 3, 5]] == 0) and np.allclose(p.sum(axis=1), 1)
    again = AppearanceMLP.from_state(model.state(), 6, cfg)
    assert np.array_equal(again.predict_proba(x), p)


def test_dictionary_cache_serves_the_same_atoms(tmp_path):
    # the models of one descriptor kind and split share one learned dictionary through the cache
    from nyud.baselines.semantic.methods import NpzFrameCache, _digest
    from nyud.baselines.semantic.model import FrameParts, ModelConfig, SemanticModel

    rng = np.random.default_rng(2)
    grid = grid_points((60, 80))
    frames = []
    for _ in range(3):
        sp = (np.arange(60)[:, None] // 20) * 4 + np.arange(80)[None, :] // 20
        parts = FrameParts(grid=grid, descriptors=rng.random((len(grid), 16)).astype(np.float32), superpixels=sp,
                           edge_superpixels=sp, prior_bins=None)
        frames.append((parts, rng.integers(1, 4, (60, 80))))
    cfg = ModelConfig(descriptor="rgb-sift", n_classes=3, atoms=8, inference="unary",
                      mlp=MLPConfig(hidden=8, max_iter=5))
    books, calls = NpzFrameCache(tmp_path), []

    def source(sample, compute):
        calls.append(sample.shape)
        return books.fetch(_digest(sample), compute)

    plain = SemanticModel(cfg).fit(lambda: iter(frames))
    first = SemanticModel(cfg).fit(lambda: iter(frames), codebook_source=source)
    assert len(list(tmp_path.rglob("*.npz"))) == 1
    second = SemanticModel(cfg).fit(lambda: iter(frames), codebook_source=source)
    assert len(calls) == 2 and calls[0] == calls[1]
    assert np.array_equal(first.codebook_.atoms, plain.codebook_.atoms)
    assert np.array_equal(second.codebook_.atoms, plain.codebook_.atoms)


def test_s_rgbd_is_computed_only_when_used():
    # RGB-SIFT on S_RGB without superpixel edges never reads S_RGBD; the sp variants and S_RGBD
    # pooling do
    from nyud.baselines.semantic.model import FrameInputs, ModelConfig, frame_parts

    rng = np.random.default_rng(0)
    x = FrameInputs(rgb=rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), depth=rng.uniform(1, 3, (48, 64)),
                    points3d=np.zeros((48, 64, 3)), normals=np.zeros((48, 64, 3)), alignment=np.eye(3))
    for config, wanted in ((ModelConfig(descriptor="rgb-sift", superpixels="rgb"), ["rgb"]),
                           (ModelConfig(descriptor="rgb-sift", superpixels="rgb", transitions="sp-rgb"), ["rgbd", "rgb"]),
                           (ModelConfig(descriptor="rgb-sift", superpixels="rgb", inference="unary", transitions="sp"),
                            ["rgb"]),
                           (ModelConfig(descriptor="rgb-sift"), ["rgbd"])):
        asked = []
        parts = frame_parts(x, config, superpixel_source=lambda which, compute, asked=asked: asked.append(which) or compute())
        assert asked == wanted
        assert (parts.edge_superpixels is None) == ("rgbd" not in wanted)


def test_appearance_cache_shares_one_network_across_priors_and_inference(tmp_path):
    # Tables 4.1-4.3: models differing only in prior / inference / transitions train one network;
    # the cached network is the one a fresh fit of the other config trains
    from nyud.baselines.semantic.methods import SemanticBaseline, SemanticConfig
    from nyud.baselines.semantic.model import FrameParts, SemanticModel

    rng = np.random.default_rng(3)
    grid = grid_points((60, 80))
    sp = (np.arange(60)[:, None] // 20) * 4 + np.arange(80)[None, :] // 20
    frames = [(FrameParts(grid=grid, descriptors=rng.random((len(grid), 16)).astype(np.float32), superpixels=sp,
                          edge_superpixels=sp, prior_bins=None), rng.integers(1, 4, (60, 80))) for _ in range(3)]
    small = {"descriptor": "rgb-sift", "atoms": 8, "hidden": 8, "mlp_max_iter": 5}
    fitted = []
    for extra in ({"inference": "unary"}, {"prior": "2d", "inference": "crf", "transitions": "rgb"}):
        baseline = SemanticBaseline(SemanticConfig(**small, **extra))
        baseline.cache = type("Cache", (), {"directory": tmp_path})()
        fitted.append(SemanticModel(baseline.model_config).fit(
            lambda: iter(frames), codebook_source=baseline._codebook_source(),
            appearance_source=baseline._appearance_source()))
    assert len(list((tmp_path / "semantic" / "appearance").rglob("*.npz"))) == 1
    fresh = SemanticModel(baseline.model_config).fit(lambda: iter(frames))
    for model in fitted:
        for key, value in fresh.appearance_.state().items():
            assert np.array_equal(model.appearance_.state()[key], value)
    assert fitted[1].prior_.size and not fitted[0].prior_.size
    # another training setting is another network
    other = SemanticBaseline(SemanticConfig(**{**small, "mlp_max_iter": 6}))
    other.cache = type("Cache", (), {"directory": tmp_path})()
    SemanticModel(other.model_config).fit(lambda: iter(frames), codebook_source=other._codebook_source(),
                                          appearance_source=other._appearance_source())
    assert len(list((tmp_path / "semantic" / "appearance").rglob("*.npz"))) == 2


def test_unary_without_prior_per_superpixel_equals_eq_4_2_per_pixel():
    # phi and the Unary Only labels computed on superpixel rows are exactly the per-pixel eq. 4.2
    from nyud.baselines.semantic.model import FrameParts, ModelConfig, SemanticModel

    rng = np.random.default_rng(4)
    grid = grid_points((60, 80))
    sp = (np.arange(60)[:, None] // 20) * 4 + np.arange(80)[None, :] // 20
    frames = [(FrameParts(grid=grid, descriptors=rng.random((len(grid), 16)).astype(np.float32), superpixels=sp,
                          edge_superpixels=sp, prior_bins=None), rng.integers(1, 4, (60, 80))) for _ in range(3)]
    model = SemanticModel(ModelConfig(descriptor="rgb-sift", n_classes=3, atoms=8, inference="unary",
                                      mlp=MLPConfig(hidden=8, max_iter=5))).fit(lambda: iter(frames))
    parts = frames[0][0]
    probs = model.appearance_.predict_proba(model.superpixel_features(parts).astype(np.float32))
    direct = -np.log(np.maximum(probs[parts.superpixels], 1e-12))
    assert np.array_equal(model.unary(parts), direct)
    labels, _ = model.predict(parts, None)
    assert labels.dtype == np.uint16 and np.array_equal(labels, np.argmin(direct, axis=2) + 1)
    # a 3D prior: phi per (superpixel, bin) pair is exactly eq. 4.2 per pixel (bins -1 = no depth)
    from nyud.baselines.semantic import priors

    n_bins = int(np.prod(priors.Prior3DConfig().shape))
    frames = [(dataclasses.replace(p, prior_bins=rng.integers(-1, n_bins, (60, 80))), y) for p, y in frames]
    model = SemanticModel(ModelConfig(descriptor="rgb-sift", n_classes=3, atoms=8, inference="unary", prior="3d",
                                      mlp=MLPConfig(hidden=8, max_iter=5))).fit(lambda: iter(frames))
    parts = frames[0][0]
    probs = model.appearance_.predict_proba(model.superpixel_features(parts).astype(np.float32))
    direct = -np.log(np.maximum(probs[parts.superpixels] * priors.lookup_prior3d(model.prior_, parts.prior_bins),
                                1e-12))
    assert np.array_equal(model.unary(parts), direct)
    assert np.array_equal(model.predict(parts, None)[0], np.argmin(direct, axis=2) + 1)


def test_cache_computes_an_entry_once_while_others_wait(tmp_path):
    # two benchmark workers asking for one network at once: one trains it, the other waits and reads it
    import threading
    import time

    from nyud.baselines.semantic.methods import NpzFrameCache

    calls, results = [], []

    def compute():
        calls.append(1)
        time.sleep(0.3)
        return {"w": np.arange(4.0) * len(calls)}

    def worker():
        results.append(NpzFrameCache(tmp_path).fetch_arrays("ab" + "0" * 62, compute)["w"])

    threads = [threading.Thread(target=worker) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1 and all(np.array_equal(r, np.arange(4.0)) for r in results)
    assert not list(tmp_path.rglob("*.lock"))  # lock files go with their holder


def _stored_training_set(samples, camera):
    from nyud.baselines.interface import DatasetInfo, TrainingSet

    train = TrainingSet.from_samples(samples, camera)
    return dataclasses.replace(train, info=DatasetInfo("toy", "1.0.0", content_hash="c0ffee"))


def test_one_fit_serves_unary_crf_and_transition_variants(tmp_path):
    # Tables 4.1-4.3 through the cache: Unary Only, CRF and a transition variant of one model share
    # one fit (no frame read again), another prior reuses the network (its features are not
    # recomputed), and the cached models / probabilities give exactly what no cache gives
    from unittest import mock

    from nyud.baselines.interface import Sample
    from nyud.baselines.semantic import methods
    from nyud.baselines.semantic.model import FrameParts, SemanticModel
    from nyud.camera import CameraParams

    scenes = _scenes(5)
    camera = CameraParams(rgb=scenes[0][2], depth=scenes[0][2])
    train = _stored_training_set([Sample(f, a) for f, a, _ in scenes[:4]], camera)
    cache = type("Cache", (), {"directory": tmp_path})()
    small = {"atoms": 8, "hidden": 8, "mlp_max_iter": 5, "n_segments": 40}

    def fitted(cls, cached=True, **extra):
        model = cls(dataclasses.replace(cls.Config(), **small, **extra))
        model.cache = cache if cached else None
        return model.train(train)

    loads = []
    train = dataclasses.replace(train, load=lambda fid, load=train.load: loads.append(fid) or load(fid))
    with mock.patch.object(SemanticModel, "superpixel_features", autospec=True,
                           side_effect=SemanticModel.superpixel_features) as features, \
            mock.patch.object(FrameParts, "descriptor_array", autospec=True,
                              side_effect=FrameParts.descriptor_array) as descriptors:
        first = fitted(methods.SemanticRgbdSift3dPriorUnary)
        assert features.call_count == 4                     # pass 2: once per training frame
        assert len(loads) == 4                              # each frame read from the dataset once
        crf = fitted(methods.SemanticRgbdSift3dPriorCrf)
        edges = fitted(methods.SemanticRgbdSift3dPriorCrfSpRgbEdges)
        read = descriptors.call_count
        other_prior = fitted(methods.SemanticRgbdSift2dPriorCrf)
        assert features.call_count == 4                     # the later fits: cached model / network
        assert len(loads) == 4 and descriptors.call_count == read  # ... read no frame, no descriptor
    assert len(list((tmp_path / "semantic" / "models").rglob("*.npz"))) == 2
    assert len(list((tmp_path / "semantic" / "appearance").rglob("*.npz"))) == 1
    plain = fitted(methods.SemanticRgbdSift3dPriorCrfSpRgbEdges, cached=False)
    for key, value in plain.model_.state().items():
        for model in (first, crf, edges):
            assert np.array_equal(model.model_.state()[key], value), key
    assert np.array_equal(other_prior.model_.appearance_.state()["w0"], plain.model_.appearance_.state()["w0"])
    assert not np.array_equal(other_prior.model_.prior_, plain.model_.prior_)
    frame = scenes[4][0]
    for model in (first, crf, edges):
        cached_labels = model.predict(frame, camera=camera).labels
        uncached = type(model)(model.config)
        uncached.set_state(model.state())
        assert np.array_equal(cached_labels, uncached.predict(frame, camera=camera).labels)
    # one P(y | f_s) entry for the frame, shared by the three variants (and the 2D-prior model)
    other_prior.predict(frame, camera=camera)
    assert len(list((tmp_path / "semantic" / "probabilities").rglob("*.npz"))) == 1


# -- end to end -------------------------------------------------------------------------------------
def _scenes(n: int):
    """A back wall and a cabinet of the wall's colour in front of it (lower than the camera's view
    of the wall, so every column's farthest point is wall): RGB cannot tell them apart, depth can."""
    from nyud.baselines.toyscenes import Box, render

    rng = np.random.default_rng(0)
    out = []
    for k in range(n):
        colour = (180, 180, 180)
        x, y = rng.uniform(-1.5, 0.5), rng.uniform(1.8, 3.0)
        boxes = [Box("floor", (-3, 0, -0.05), (3, 6, 0), (150, 120, 90)), Box("wall", (-3, 4, 0), (3, 4.1, 3), colour),
                 Box("cabinet", (x, y, 0), (x + rng.uniform(0.6, 1.2), y + 0.5, rng.uniform(0.5, 0.9)), colour)]
        out.append(render(boxes, width=160, height=120, seed=k, frame_id=f"s{k}/d-{k}.0-0",
                          names=("floor", "wall", "cabinet"), pitch_deg=rng.uniform(10, 25)))
    return out


def test_depth_models_beat_rgb_only_where_depth_separates_the_classes(tmp_path):
    from threadpoolctl import threadpool_limits

    from nyud.baselines import artifacts
    from nyud.baselines.interface import Sample, TrainingSet
    from nyud.baselines.semantic import methods
    from nyud.camera import CameraParams

    scenes = _scenes(9)
    camera = CameraParams(rgb=scenes[0][2], depth=scenes[0][2])
    train = TrainingSet.from_samples([Sample(f, a) for f, a, _ in scenes[:6]], camera)

    def score(cls) -> float:
        model = cls(dataclasses.replace(cls.Config(), atoms=32, hidden=50, mlp_max_iter=100)).train(train)
        accs = []
        for frame, ann, _ in scenes[6:]:
            pred = model.predict(frame, camera=camera)
            truth = methods.frame_labels(ann, "nyuv1")
            assert pred.labels.dtype == np.uint16 and pred.labels.shape == truth.shape
            accs.append(np.mean([np.mean(pred.labels[truth == c] == c) for c in np.unique(truth[truth > 0])]))
        restored = cls(model.config)
        restored.set_state(model.state())
        again = restored.predict(scenes[6][0], camera=camera)
        assert np.array_equal(again.labels, model.predict(scenes[6][0], camera=camera).labels)
        path = tmp_path / f"{cls.name}.zip"  # through the real artifact (npz + JSON, no pickle)
        artifacts.save(model, path)
        again = artifacts.load(path, expected=cls).predict(scenes[6][0], camera=camera)
        assert np.array_equal(again.labels, model.predict(scenes[6][0], camera=camera).labels)
        return float(np.mean(accs))

    with threadpool_limits(1):
        rgb = score(methods.SemanticRgbSiftCrf)
        depth = score(methods.SemanticRgbdSift3dPriorCrf)
    assert depth > rgb + 0.1, (rgb, depth)
    assert depth > 0.8


def test_semantic_drawer_marks_errors_and_has_a_legend():
    from types import SimpleNamespace

    import cv2

    from nyud.leaderboard.drawers.semantic import draw_semantic
    from nyud.leaderboard.drawings import FrameView, has_legend

    frame, ann, _ = _scenes(1)[0]
    from nyud.baselines.semantic.methods import frame_labels

    truth = frame_labels(ann, "nyuv1")
    methods_labels = truth.copy()
    methods_labels[:10] = 6  # floor on the top rows (wall there): some wrong pixels
    png = cv2.imencode(".png", methods_labels.astype(np.uint16))[1].tobytes()
    dataset = SimpleNamespace(read_frame=lambda fid: frame, read_annotation=lambda fid: ann)
    submission = SimpleNamespace(files=[f"{frame.frame_id}.png"], read=lambda name: png)
    result = SimpleNamespace(method="semantic-test", extra={"class_set": "nyuv1"}, config={})
    fig = draw_semantic(FrameView(result=result, frame_id=frame.frame_id, dataset=dataset, submission=submission))
    assert has_legend(fig)
    right = np.mean((methods_labels == truth)[truth > 0]) * 100
    assert fig.axes[2].get_title() == f"{right:.1f}% of scored pixels right" and right < 100
