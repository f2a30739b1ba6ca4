"""A minimal baseline for artifact and registry tests (importable helper, not tests)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.baselines.interface import Baseline, FramePrediction


@dataclass(frozen=True)
class ConstantConfig:
    k: int = 1


class ConstantStructure(Baseline):
    """Predicts structure class 4 for every region; its trained state is that one value."""

    name = "constant-structure"
    task = "structure"
    Config = ConstantConfig

    def fit(self, train):
        self.value = 4

    def predict(self, frame, *, camera, regions=None):
        return FramePrediction(structure={r: self.value for r in np.unique(regions) if r > 0})

    def state(self):
        return {"value": self.value}

    def set_state(self, state):
        self.value = state["value"]
