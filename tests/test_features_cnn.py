"""Window feature extractors: a user's ONNX model (a tiny one built here with the onnx package)
and the small from-scratch CNN (trains, and round-trips through plain arrays)."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.baselines.features.cnn import OnnxFeatures, SmallCNN, SmallCNNConfig
from nyud.errors import InputFormatError


def tiny_onnx(path, size=8):
    """x (N, 3, size, size) -> global average pool -> (N, 3) 'pool' and 2 * pool 'twice'."""
    import onnx
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 3, size, size])
    pool = helper.make_tensor_value_info("pool", TensorProto.FLOAT, ["N", 3])
    twice = helper.make_tensor_value_info("twice", TensorProto.FLOAT, ["N", 3])
    two = helper.make_tensor("two", TensorProto.FLOAT, [1], [2.0])
    nodes = [helper.make_node("GlobalAveragePool", ["x"], ["g"]),
             helper.make_node("Flatten", ["g"], ["pool"]),
             helper.make_node("Mul", ["pool", "two"], ["twice"])]
    graph = helper.make_graph(nodes, "tiny", [x], [pool, twice], initializer=[two])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path


def test_onnx_features_equal_hand_computation(tmp_path):
    path = tiny_onnx(tmp_path / "tiny.onnx")
    rng = np.random.default_rng(0)
    windows = (rng.random((3, 16, 16, 3)) * 255).astype(np.float32)  # resized to 8 x 8 (area)
    mean, std = (0.5, 0.4, 0.3), (0.2, 0.25, 0.5)
    feats = OnnxFeatures(str(path), mean=mean, std=std).transform(windows)
    # area downsampling keeps the mean: the pooled value is the normalised window mean
    expected = (windows.mean(axis=(1, 2)) / 255.0 - np.array(mean)) / np.array(std)
    np.testing.assert_allclose(feats, expected, rtol=1e-4, atol=1e-5)
    twice = OnnxFeatures(str(path), output="twice", mean=mean, std=std).transform(windows)
    np.testing.assert_allclose(twice, 2 * expected, rtol=1e-4, atol=1e-5)
    with pytest.raises(InputFormatError, match="no such output"):
        OnnxFeatures(str(path), output="fc6").transform(windows)
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(InputFormatError, match="bad.onnx"):
        OnnxFeatures(str(bad)).transform(windows)


def test_small_cnn_learns_and_round_trips():
    pytest.importorskip("torch")
    rng = np.random.default_rng(1)
    n = 48
    labels = np.arange(n) % 2
    windows = rng.random((n, 61, 61, 3)).astype(np.float32) * 60
    rows = np.arange(61) % 8 < 4
    windows[labels == 0] += 150 * rows[None, :, None, None]  # horizontal stripes
    windows[labels == 1] += 150 * rows[None, None, :, None]  # vertical stripes
    cfg = SmallCNNConfig(epochs=12, hidden=16, channels=(4, 8, 8), batch_size=16)
    cnn = SmallCNN(cfg).fit(windows, labels)
    assert cnn.loss_curve_[-1] < 0.5 * cnn.loss_curve_[0]
    feats = cnn.transform(windows)
    assert feats.shape == (n, 16) and np.all(feats >= 0)  # after the ReLU
    from sklearn.linear_model import LogisticRegression

    assert LogisticRegression(max_iter=500).fit(feats, labels).score(feats, labels) == 1.0
    again = SmallCNN.from_arrays(cnn.to_arrays(), cfg)
    np.testing.assert_array_equal(again.transform(windows), feats)
    with pytest.raises(RuntimeError, match="not fitted"):
        SmallCNN(cfg).transform(windows)
