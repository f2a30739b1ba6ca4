"""CNN features of region windows (thesis sections 5.8, 5.9.3) behind one extractor interface.

The thesis takes the first fully connected layer of an ImageNet-pretrained network (Krizhevsky
et al. [23]) on each region's window (:mod:`nyud.baselines.features.windows`). No pretrained
weights can be downloaded here, so nyud has two extractors with one interface,
``transform(windows) -> (N, D) float32`` on ``(N, 244, 244, 3)`` float windows in 0..255:

- :class:`SmallCNN` — **not the thesis's pretrained network**: a small convolutional network
  trained from scratch on CPU (PyTorch) on the training windows, to classify them into the
  region classes; its feature is the first fully connected hidden layer (after the ReLU), as in
  the thesis. Architecture: 4×4 area downsampling of the 244 px window to 61 px, then
  conv 5×5/2 (16) → ReLU → max-pool 2 → conv 3×3 (32) → ReLU → max-pool 2 → conv 3×3 (64) →
  ReLU → average pool to 4×4 → fc 1024→``hidden`` (the feature) → ReLU → fc → classes; Adam,
  cross-entropy, weight decay. Its weights are saved as plain arrays (npz), never pickled.
- :class:`OnnxFeatures` — any ONNX model a user supplies (``cnn_model=PATH``), run with
  onnxruntime: a user holding the original network exported to ONNX (with its fc6 layer as an
  output) reproduces the thesis's setting. Windows are resized to the model's input size and
  normalised as ``(x / 255 − mean) / std`` (ImageNet's by default), in NCHW layout.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import cv2
import numpy as np

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class WindowFeatures(Protocol):
    """A window feature extractor."""

    def transform(self, windows: np.ndarray) -> np.ndarray:
        """``(N, S, S, 3)`` float windows (0..255) -> ``(N, D)`` float32 features."""


def downsample(windows: np.ndarray, size: int) -> np.ndarray:
    """Area-average windows to ``size × size`` (float32, channels last)."""
    windows = np.asarray(windows, dtype=np.float32)
    if windows.shape[1] == size and windows.shape[2] == size:
        return windows
    out = np.empty((windows.shape[0], size, size, windows.shape[3]), np.float32)
    for i, w in enumerate(windows):
        out[i] = cv2.resize(w, (size, size), interpolation=cv2.INTER_AREA)
    return out


@dataclass(frozen=True)
class SmallCNNConfig:
    """Settings of :class:`SmallCNN` (module docstring)."""

    input_size: int = 61
    channels: tuple[int, int, int] = (16, 32, 64)
    hidden: int = 128
    epochs: int = 10
    batch_size: int = 64
    learning_rate: float = 2e-3
    weight_decay: float = 1e-4
    seed: int = 0
    threads: int = 1


def _network(cfg: SmallCNNConfig, n_classes: int):
    import torch.nn as nn

    c1, c2, c3 = cfg.channels
    features = nn.Sequential(
        nn.Conv2d(3, c1, 5, stride=2, padding=2), nn.ReLU(), nn.MaxPool2d(2),
        nn.Conv2d(c1, c2, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
        nn.Conv2d(c2, c3, 3, padding=1), nn.ReLU(), nn.AdaptiveAvgPool2d(4), nn.Flatten(),
        nn.Linear(c3 * 16, cfg.hidden), nn.ReLU())
    return features, nn.Linear(cfg.hidden, n_classes)


@dataclass
class SmallCNN:
    """A small CNN trained from scratch (module docstring); scikit-learn conventions."""

    config: SmallCNNConfig = field(default_factory=SmallCNNConfig)

    def _tensor(self, windows: np.ndarray):
        import torch

        x = downsample(windows, self.config.input_size)
        x = (x / 255.0 - self.mean_) / self.std_
        return torch.from_numpy(np.ascontiguousarray(x.transpose(0, 3, 1, 2), dtype=np.float32))

    def fit(self, windows: np.ndarray, labels: np.ndarray) -> SmallCNN:
        """Train on ``(N, S, S, 3)`` windows (any S; downsampled to ``input_size``) and labels."""
        import torch

        cfg = self.config
        torch.manual_seed(cfg.seed)
        torch.set_num_threads(max(1, cfg.threads))
        small = downsample(windows, cfg.input_size) / 255.0
        self.mean_ = small.mean(axis=(0, 1, 2)).astype(np.float32)
        self.std_ = (small.std(axis=(0, 1, 2)) + 1e-6).astype(np.float32)
        self.classes_, y = np.unique(np.asarray(labels), return_inverse=True)
        features, head = _network(cfg, self.classes_.size)
        model = torch.nn.Sequential(features, head)
        x = self._tensor(windows)
        target = torch.from_numpy(y.astype(np.int64))
        opt = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate, weight_decay=cfg.weight_decay)
        gen = torch.Generator().manual_seed(cfg.seed)
        model.train()
        self.loss_curve_ = []
        for _ in range(cfg.epochs):
            order = torch.randperm(x.shape[0], generator=gen)
            total = 0.0
            for start in range(0, x.shape[0], cfg.batch_size):
                idx = order[start:start + cfg.batch_size]
                opt.zero_grad()
                loss = torch.nn.functional.cross_entropy(model(x[idx]), target[idx])
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(idx)
            self.loss_curve_.append(total / max(1, x.shape[0]))
        self.weights_ = {k: v.detach().numpy().copy() for k, v in features.state_dict().items()}
        self.head_ = {k: v.detach().numpy().copy() for k, v in head.state_dict().items()}
        return self

    def _features_module(self):
        import torch

        if not hasattr(self, "weights_"):
            raise RuntimeError("SmallCNN is not fitted: call fit() first")
        features, _ = _network(self.config, int(np.asarray(self.classes_).size))
        features.load_state_dict({k: torch.from_numpy(np.asarray(v)) for k, v in self.weights_.items()})
        features.eval()
        return features

    def transform(self, windows: np.ndarray) -> np.ndarray:
        """The first fully connected layer's activations, ``(N, hidden)`` float32."""
        import torch

        if len(windows) == 0:
            return np.zeros((0, self.config.hidden), np.float32)
        torch.set_num_threads(max(1, self.config.threads))
        module = self._features_module()
        out = []
        with torch.no_grad():
            x = self._tensor(windows)
            for start in range(0, x.shape[0], 256):
                out.append(module(x[start:start + 256]).numpy())
        return np.concatenate(out).astype(np.float32)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The fitted model as named arrays (for an npz; with :meth:`from_arrays`)."""
        out = {f"w.{k}": np.asarray(v) for k, v in self.weights_.items()}
        out |= {f"h.{k}": np.asarray(v) for k, v in self.head_.items()}
        out |= {"mean": self.mean_, "std": self.std_, "classes": np.asarray(self.classes_)}
        return out

    @classmethod
    def from_arrays(cls, arrays: dict, config: SmallCNNConfig) -> SmallCNN:
        model = cls(config)
        model.weights_ = {k[2:]: np.asarray(v) for k, v in arrays.items() if k.startswith("w.")}
        model.head_ = {k[2:]: np.asarray(v) for k, v in arrays.items() if k.startswith("h.")}
        model.mean_ = np.asarray(arrays["mean"], np.float32)
        model.std_ = np.asarray(arrays["std"], np.float32)
        model.classes_ = np.asarray(arrays["classes"])
        return model


@dataclass(frozen=True)
class OnnxFeatures:
    """Features from a user's ONNX model (module docstring).

    Attributes
    ----------
    path
        The ``.onnx`` file.
    output
        Name of the graph output to use (default: the first).
    mean, std
        Per-channel normalisation of ``x / 255``.
    """

    path: str
    output: str = ""
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD

    def _session(self):
        import onnxruntime as ort

        from nyud.errors import InputFormatError

        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        try:
            return ort.InferenceSession(str(self.path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own hierarchy
            raise InputFormatError(f"not a readable ONNX model ({exc})", path=self.path,
                                   field="cnn_model") from None

    def transform(self, windows: np.ndarray) -> np.ndarray:
        from nyud.errors import InputFormatError

        session = self._session()
        inp = session.get_inputs()[0]
        shape = inp.shape
        if len(shape) != 4 or shape[1] != 3:
            raise InputFormatError("the ONNX model's input must be N x 3 x H x W", path=self.path,
                                   field=f"input {inp.name}", expected="[N, 3, H, W]", got=shape)
        size = shape[2] if isinstance(shape[2], int) else np.shape(windows)[1]
        names = [o.name for o in session.get_outputs()]
        output = self.output or names[0]
        if output not in names:
            raise InputFormatError("the ONNX model has no such output", path=self.path,
                                   field="cnn_output", expected=names, got=output)
        x = downsample(windows, int(size)) / 255.0
        x = (x - np.asarray(self.mean, np.float32)) / np.asarray(self.std, np.float32)
        x = np.ascontiguousarray(x.transpose(0, 3, 1, 2), dtype=np.float32)
        fixed_batch = isinstance(shape[0], int)
        out = []
        for i in range(0, x.shape[0], 1 if fixed_batch else 64):
            batch = x[i:i + (1 if fixed_batch else 64)]
            out.append(np.asarray(session.run([output], {inp.name: batch})[0]).reshape(batch.shape[0], -1))
        if not out:
            return np.zeros((0, 0), np.float32)
        return np.concatenate(out).astype(np.float32)
