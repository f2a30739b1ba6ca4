"""Multinomial logistic regression trained by plain mini-batch SGD, as the ECCV'12 code trains
its support and structure-class classifiers.

Facts from the authors' released code (``Params.m``, ``train_support_classifier.m``,
``train_structure_class_classifier.m``, ``nn_train_sgd.m``, ``nn_update_weights.m``; public
copies nazikus/nyu-seg and arron2003/rgbd2full3d ``NYUparser/``): the inputs are standardised
(training mean and standard deviation); the model is one softmax layer; training shuffles the
data every epoch and walks it in mini-batches of 100, one update per batch, ``W <- W - eta * dW
- lambda * W``, until ``numUpdates`` updates are made. The support classifier uses
``eta = 0.0001``, 40,000 updates and no weight decay; the structure-class classifier
``eta = 0.0005``, 5,000 updates and ``lambda = 0.0001``.

Our reading where the code is not in the public copies: ``dW`` is the gradient of the
cross-entropy *summed* over the batch (the code divides the batch loss by the batch size only
to print it), weights start at zero (the problem is convex), and a missing feature (NaN, a
region without depth) is imputed with the training mean, i.e. 0 after standardising.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np


def _empty() -> np.ndarray:
    return np.zeros(0)


@dataclass
class SoftmaxSGD:
    """Softmax regression by mini-batch SGD (see the module docstring); scikit-learn-like
    ``fit`` / ``predict_proba`` / ``classes_``. Stored as arrays (a nyud dataclass, no pickle)."""

    eta: float = 1e-4
    updates: int = 40000
    batch: int = 100
    decay: float = 0.0
    seed: int = 0
    classes_: np.ndarray = field(default_factory=_empty)
    mean_: np.ndarray = field(default_factory=_empty)
    scale_: np.ndarray = field(default_factory=_empty)
    coef_: np.ndarray = field(default_factory=_empty)
    intercept_: np.ndarray = field(default_factory=_empty)

    def _standardise(self, x: np.ndarray) -> np.ndarray:
        z = (np.asarray(x, np.float64) - self.mean_) / self.scale_
        return np.where(np.isfinite(z), z, 0.0)

    def fit(self, x: np.ndarray, y: np.ndarray) -> SoftmaxSGD:
        x = np.asarray(x, np.float64)
        y = np.asarray(y)
        self.classes_, target = np.unique(y, return_inverse=True)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)     # an all-NaN column: mean 0, scale 1
            mean = np.nanmean(x, axis=0) if len(x) else np.zeros(x.shape[1])
            std = np.nanstd(x, axis=0) if len(x) else np.ones(x.shape[1])
        self.mean_ = np.where(np.isfinite(mean), mean, 0.0)
        self.scale_ = np.where(np.isfinite(std) & (std > 0), std, 1.0)
        z = self._standardise(x)
        n, d = z.shape
        c = len(self.classes_)
        w = np.zeros((d, c))
        bias = np.zeros(c)
        onehot = np.eye(c)[target]
        rng = np.random.default_rng(self.seed)
        made = 0
        while made < self.updates and n:
            order = rng.permutation(n)
            zo, yo = z[order], onehot[order]             # one gather per epoch; batches are views
            for start in range(0, n, self.batch):
                zb = zo[start: start + self.batch]
                logits = zb @ w
                logits += bias
                logits -= logits.max(axis=1, keepdims=True)
                p = np.exp(logits, out=logits)
                p /= p.sum(axis=1, keepdims=True)
                p -= yo[start: start + self.batch]           # d(summed cross-entropy) / d(logits)
                if self.decay:
                    w *= 1.0 - self.decay
                    bias *= 1.0 - self.decay
                w -= self.eta * (zb.T @ p)
                bias -= self.eta * p.sum(axis=0)
                made += 1
                if made >= self.updates:
                    break
        self.coef_, self.intercept_ = w, bias
        return self

    def decision_function(self, x: np.ndarray) -> np.ndarray:
        return self._standardise(x) @ self.coef_ + self.intercept_

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        logits = self.decision_function(x)
        logits -= logits.max(axis=1, keepdims=True)
        p = np.exp(logits)
        return p / p.sum(axis=1, keepdims=True)

    def predict(self, x: np.ndarray) -> np.ndarray:
        return self.classes_[np.argmax(self.decision_function(x), axis=1)]
