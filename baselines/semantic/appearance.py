"""The appearance model P(y_i | f_s) of thesis section 4.4.1: one hidden layer (H = 1000), softmax.

Trained with scikit-learn's ``MLPClassifier`` (cross-entropy; our choices, the thesis names
none: ReLU units, Adam with learning rate 1e-3, L2 penalty ``alpha`` 1e-4, mini-batches of 200,
at most ``max_iter`` epochs, stopping when the training loss improves by less than 1e-4 for 10
epochs; no held-out early stopping, the training sets are small). The fitted weights are kept as
arrays and the forward pass is evaluated here (``predict_proba``), so a saved model is arrays
only (no pickle, no estimator to unpickle). Classes absent from the training data get
probability 0 (the network has outputs only for the classes it saw).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MLPConfig:
    hidden: int = 1000
    alpha: float = 1e-4
    learning_rate: float = 1e-3
    max_iter: int = 200
    seed: int = 0


class AppearanceMLP:
    """``fit(x, y)`` / ``predict_proba(x)`` over class ids ``1..C`` (scikit-learn conventions)."""

    def __init__(self, n_classes: int, config: MLPConfig = MLPConfig()) -> None:
        self.n_classes = n_classes
        self.config = config

    def fit(self, x: np.ndarray, y: np.ndarray) -> AppearanceMLP:
        import warnings

        from sklearn.exceptions import ConvergenceWarning
        from sklearn.neural_network import MLPClassifier

        c = self.config
        present = np.unique(y)
        if present.size == 1:  # one class only: it gets probability 1
            self.weights_ = (np.zeros((x.shape[1], 1)), np.zeros((1, 1)))
            self.biases_ = (np.zeros(1), np.zeros(1))
            self.classes_ = present.astype(np.int64)
            return self
        net = MLPClassifier(hidden_layer_sizes=(c.hidden,), activation="relu", solver="adam", alpha=c.alpha,
                            learning_rate_init=c.learning_rate, max_iter=c.max_iter, tol=1e-4,
                            n_iter_no_change=10, random_state=c.seed, batch_size=min(200, len(x)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            net.fit(x, y)
        self.weights_ = tuple(np.asarray(w, np.float64) for w in net.coefs_)
        self.biases_ = tuple(np.asarray(b, np.float64) for b in net.intercepts_)
        self.classes_ = np.asarray(net.classes_, np.int64)
        self.n_iter_ = int(net.n_iter_)
        return self

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        """``(S, C)`` class probabilities (column ``c - 1`` = class ``c``)."""
        if not hasattr(self, "weights_"):
            raise RuntimeError("AppearanceMLP is not fitted; call fit first")
        out = np.zeros((len(x), self.n_classes))
        if len(self.classes_) == 1:
            out[:, self.classes_[0] - 1] = 1.0
            return out
        hidden = np.maximum(x @ self.weights_[0] + self.biases_[0], 0.0)
        logits = hidden @ self.weights_[1] + self.biases_[1]
        if logits.shape[1] == 1:  # scikit-learn's binary case: one logistic output
            p1 = 1.0 / (1.0 + np.exp(-logits[:, 0]))
            probs = np.stack([1 - p1, p1], axis=1)
        else:
            logits -= logits.max(axis=1, keepdims=True)
            probs = np.exp(logits)
            probs /= probs.sum(axis=1, keepdims=True)
        out[:, self.classes_ - 1] = probs
        return out

    def state(self) -> dict[str, np.ndarray]:
        return {"w0": self.weights_[0], "w1": self.weights_[1], "b0": self.biases_[0], "b1": self.biases_[1],
                "classes": self.classes_}

    @classmethod
    def from_state(cls, state: dict, n_classes: int, config: MLPConfig = MLPConfig()) -> AppearanceMLP:
        model = cls(n_classes, config)
        model.weights_ = (np.asarray(state["w0"]), np.asarray(state["w1"]))
        model.biases_ = (np.asarray(state["b0"]), np.asarray(state["b1"]))
        model.classes_ = np.asarray(state["classes"], np.int64)
        return model
