"""End to end on the synthetic generator's real output: import, compare with its exact truth."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nyud.annotations import vocab
from nyud.annotations.importer import import_labelme
from nyud.annotations.support import to_nyu_rows, validate_support


@pytest.mark.slow
def test_synthetic_frames_import_close_to_truth(tmp_path):
    synth = pytest.importorskip("nyud.synth.generator")
    out = tmp_path / "synth"
    synth.generate(out, synth.SynthConfig(scenes=1, seed=3, duration=0.4, calibration_views=0))
    anns, report = import_labelme(out / "labelme", support_dir=out / "support")
    assert anns and report.skipped == 0 and not report.unknown_names
    for frame_id, a in anns.items():
        truth = np.load(out / "truth" / f"{frame_id}.npz")
        names = json.loads((out / "truth" / f"{frame_id}.json").read_text())["class_names"]
        lut = np.array([0] + [vocab.names_to_ids[n] for n in names])
        labels = lut[truth["labels"]]
        # on the pixels the annotator labelled: the annotator model (nyud.synth.annotate.AnnotatorModel)
        # leaves a border frame and some objects unlabelled, as the NYU V2 annotators did
        both = (labels > 0) & (a.labels > 0)
        agree = np.mean(a.labels[both] == labels[both])
        assert agree > 0.95  # annotator jitter and skipped slivers
        assert 0.02 < np.mean(a.labels == 0) < 0.6
        assert a.support and validate_support(a) == []
        assert len(to_nyu_rows(a)[0]) >= 1
