"""Hostile input (issue 12 section 7): each case is one clear problem or error, exit 2, nothing
lost — reproduced here."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from nyud.errors import InputFormatError, SubmissionError

DEEP = "[" * 100_000 + "]" * 100_000


def test_deeply_nested_json_manifest_and_support_json(tmp_path):
    from nyud.metrics.scoring import score_submission
    from tests.test_score_submission import MemoryGroundTruth, make_annotation

    anns = {a.frame_id: a for a in (make_annotation(i) for i in range(2))}
    gt = MemoryGroundTruth(annotations=anns, splits={"default": {"test": list(anns)}})
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "manifest.json").write_text(DEEP)
    with pytest.raises(SubmissionError, match="nested too deeply"):
        score_submission(sub, gt)
    (sub / "manifest.json").write_text(json.dumps({"method": "m", "task": "support", "dataset": "toy@1.0.0"}))
    (sub / "support.json").write_text(DEEP)
    with pytest.raises(SubmissionError, match="support.json.*nested too deeply"):
        score_submission(sub, gt)


def test_deeply_nested_labelme_json_is_a_skipped_file(tmp_path):
    from nyud.annotations.importer import import_labelme

    (tmp_path / "s_1").mkdir()
    (tmp_path / "s_1" / "deep.json").write_text(DEEP)
    anns, report = import_labelme(tmp_path)
    assert not anns and report.skipped == 1
    assert "nested too deeply" in str(report.problems[0])


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_fifo_in_a_submission_is_a_problem_never_opened(tmp_path):
    from nyud.metrics.submission import open_submission

    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "manifest.json").write_text(json.dumps({"method": "m", "task": "semantic", "dataset": "t@1"}))
    os.mkfifo(sub / "room_0001.png")
    opened = open_submission(sub)  # returns at once: the FIFO is not read
    assert "room_0001.png" not in opened.files
    assert any("not a regular file (FIFO)" in p for p in opened.problems)


def test_huge_labelme_circle_is_clipped_not_dropped():
    from nyud.annotations.labelme import Shape, shape_mask

    big = Shape(name="rug", kind="circle", points=np.array([[5.0, 4.0], [5.0 + 5e12, 4.0]]), where="rug")
    mask = shape_mask(big, 8, 10)
    assert mask.all()  # the disc covers the whole image
    # a far-away huge circle whose edge crosses the image: the exact disc clipped to it
    edge = Shape(name="rug", kind="circle", points=np.array([[5e12 + 4.0, 3.0], [4.0, 3.0]]), where="rug")
    m = shape_mask(edge, 8, 10)
    assert m[:, 4:].all() and not m[:, :4].any()


def test_pnm_header_number_with_thousands_of_digits():
    from nyud.rawdump import parse_pnm_header

    with pytest.raises(InputFormatError, match="header number too long"):
        parse_pnm_header(b"P5 " + b"9" * 5000 + b" 480 65535\n", b"P5", "d-1.0-1.pgm")


def test_closed_pipe_exits_quietly(tmp_path):
    # `nyud baseline list | head`: the reader has gone away; no BrokenPipeError traceback
    script = ("import os, sys\n"
              "r, w = os.pipe()\nos.close(r)\nos.dup2(w, 1)\n"
              "from nyud.cli import main\n"
              "sys.exit(main(['--quiet', 'baseline', 'list']))\n")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert "Traceback" not in result.stderr and "BrokenPipe" not in result.stderr, result.stderr
    assert result.returncode == 141
