"""`nyud score` end to end on a real dataset store (and --record into the leaderboard store)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from nyud.cli import main
from nyud.records import Frame
from nyud.store import DatasetStore
from tests.test_score_submission import NAMES, SHAPE, make_annotation


def build_store(root: Path) -> list[str]:
    store = DatasetStore(root)
    ids = []
    with store.create("toy", "1.0.0", names=NAMES) as writer:
        for i in range(4):
            ann = make_annotation(i)
            rng = np.random.default_rng(i)
            frame = Frame(rgb=rng.integers(0, 255, (*SHAPE, 3), dtype=np.uint8),
                          depth=rng.uniform(1, 4, SHAPE).astype(np.float32),
                          frame_id=ann.frame_id, scene_id="room_0001", scene_type="room")
            writer.add_frame(frame, ann)
            ids.append(ann.frame_id)
        writer.set_splits({"default": {"train": ids[:2], "test": ids[2:]}})
    return ids


def write_submission(folder: Path, ids, labels_of, dataset="toy@1.0.0") -> Path:
    folder.mkdir()
    (folder / "manifest.json").write_text(json.dumps(
        {"method": "copy-gt", "task": "semantic", "dataset": dataset, "split": "test",
         "classes": "vocabulary"}))
    for fid in ids:
        path = folder / f"{fid}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), labels_of(fid).astype(np.uint16))
    return folder


def test_score_command(tmp_path, capsys):
    ids = build_store(tmp_path / "datasets")
    anns = {a.frame_id: a for a in (make_annotation(i) for i in range(4))}
    sub = write_submission(tmp_path / "sub", ids[2:], lambda f: anns[f].labels)
    out = tmp_path / "results" / "r.json"
    code = main(["--quiet", "score", str(sub), "--store", str(tmp_path / "datasets"), "-o", str(out)])
    assert code == 0
    table = capsys.readouterr().out
    assert "class accuracy" in table and "100.00" in table
    result = json.loads(out.read_text())
    assert result["metrics"]["pixel_accuracy"] == 1.0 and result["split"] == "test"
    ds = DatasetStore(tmp_path / "datasets").open("toy", "1.0.0")
    assert result["dataset"]["content_hash"] == ds.content_hash

    db = tmp_path / "lb.sqlite"
    code = main(["--quiet", "score", str(sub), "--store", str(tmp_path / "datasets"), "--json",
                 "--record", "--db", str(db)])
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    from nyud.leaderboard.store import ResultsStore

    assert db.exists() and ResultsStore(db, datasets=tmp_path / "datasets")
    assert printed["method"] == "copy-gt"


def test_bad_submission_exits_2_listing_problems(tmp_path, capsys):
    ids = build_store(tmp_path / "datasets")
    sub = write_submission(tmp_path / "sub", ids[3:], lambda f: np.full(SHAPE, 7))
    code = main(["--quiet", "score", str(sub), "--store", str(tmp_path / "datasets")])
    err = capsys.readouterr().err
    assert code == 2
    assert "2 problems" in err and "missing prediction" in err and "label out of range" in err
    wrong = write_submission(tmp_path / "wrong", ids[2:], lambda f: np.zeros(SHAPE), dataset="toy@9.9.9")
    assert main(["--quiet", "score", str(wrong), "--store", str(tmp_path / "datasets")]) == 2
    assert "toy@9.9.9" in capsys.readouterr().err
    assert main(["--quiet", "score", str(tmp_path / "nope")]) == 2


def test_options_reach_the_metrics(tmp_path, capsys):
    ids = build_store(tmp_path / "datasets")
    anns = {a.frame_id: a for a in (make_annotation(i) for i in range(4))}

    def half_unpredicted(fid):
        labels = anns[fid].labels.copy()
        labels[:, : SHAPE[1] // 2] = 0
        return labels

    sub = write_submission(tmp_path / "sub", ids[2:], half_unpredicted)
    store = str(tmp_path / "datasets")
    assert main(["--quiet", "score", str(sub), "--store", store, "--json"]) == 0
    default = json.loads(capsys.readouterr().out)
    assert main(["--quiet", "score", str(sub), "--store", store, "--json", "--unpredicted", "drop"]) == 0
    dropped = json.loads(capsys.readouterr().out)
    assert default["metrics"]["pixel_accuracy"] == pytest.approx(0.5, abs=0.1)
    assert dropped["metrics"]["pixel_accuracy"] == 1.0  # NYU eval_seg.m: unpredicted not evaluated
    assert dropped["options"]["unpredicted"] == "drop"
    assert main(["--quiet", "score", str(sub), "--store", store, "--widths", "1,x"]) == 2
    assert "widths" in capsys.readouterr().err


@pytest.mark.parametrize("args", [["score", "--help"]])
def test_help(args, capsys):
    with pytest.raises(SystemExit) as info:
        main(args)
    assert info.value.code == 0 and "submission" in capsys.readouterr().out


def _zip_folder(folder: Path, target: Path, compression: int) -> Path:
    import zipfile

    with zipfile.ZipFile(target, "w", compression) as archive:
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                archive.write(path, path.relative_to(folder).as_posix())
    return target


@pytest.mark.parametrize("compression", ["stored", "deflated"])
def test_corrupt_zip_member_is_a_problem_not_a_traceback(tmp_path, compression):
    import subprocess
    import sys
    import zipfile

    ids = build_store(tmp_path / "datasets")
    anns = {a.frame_id: a for a in (make_annotation(i) for i in range(4))}
    folder = write_submission(tmp_path / "sub", ids[2:], lambda f: anns[f].labels)
    mode = zipfile.ZIP_STORED if compression == "stored" else zipfile.ZIP_DEFLATED
    archive = _zip_folder(folder, tmp_path / "sub.zip", mode)
    member = f"{ids[2]}.png"
    with zipfile.ZipFile(archive) as z:
        info = z.getinfo(member)
    data = bytearray(archive.read_bytes())
    # the member's data starts after its local header (30 bytes + name + extra)
    name_len, extra_len = int.from_bytes(data[info.header_offset + 26:info.header_offset + 28], "little"), \
        int.from_bytes(data[info.header_offset + 28:info.header_offset + 30], "little")
    start = info.header_offset + 30 + name_len + extra_len
    data[start + info.compress_size // 2] ^= 0xFF
    archive.write_bytes(bytes(data))
    proc = subprocess.run([sys.executable, "-m", "nyud", "--quiet", "score", str(archive),
                           "--store", str(tmp_path / "datasets")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "1 problem in the submission" in proc.stderr, proc.stderr
    assert proc.stderr.count("unreadable archive member") == 1, proc.stderr
    assert member in proc.stderr


@pytest.mark.parametrize("widths", ["0,2", "2,-1", "1.5", "1,,2", "x"])
def test_bad_widths_are_rejected_at_parse_time(tmp_path, capsys, widths):
    # rejected before the submission is even opened (it does not exist here)
    assert main(["--quiet", "score", str(tmp_path / "nope"), "--widths", widths]) == 2
    err = capsys.readouterr().err
    assert "field '--widths'" in err and "positive integers" in err and "Traceback" not in err


def test_results_trace_their_submission_and_only_scored_ones_are_marked_scored(tmp_path, capsys):
    import hashlib

    from nyud.leaderboard.store import ResultsStore

    datasets = tmp_path / "datasets"
    ids = build_store(datasets)
    anns = {a.frame_id: a for a in (make_annotation(i) for i in range(4))}
    sub = write_submission(tmp_path / "sub", ids[2:], lambda f: anns[f].labels)
    out = tmp_path / "r.json"
    db = tmp_path / "lb.sqlite"
    assert main(["--quiet", "score", str(sub), "--store", str(datasets), "-o", str(out),
                 "--record", "--db", str(db)]) == 0
    result = json.loads(out.read_text())
    # the folder digest, recomputed by hand from sha256 of each file (sorted by path)
    listing = "".join(f"{p.relative_to(sub).as_posix()}\0{hashlib.sha256(p.read_bytes()).hexdigest()}\n"
                      for p in sorted(sub.rglob("*"), key=lambda p: p.relative_to(sub).as_posix())
                      if p.is_file())
    assert result["submission"]["sha256"] == "sha256:" + hashlib.sha256(listing.encode()).hexdigest()
    assert result["options"]["class_mean"] == "present" and result["nyud_version"]
    assert ResultsStore(db).results()[0].provenance == "scored"  # nyud score --record
    # the same file added by hand is "reported"; re-scored to the same numbers it is "scored"
    hand = tmp_path / "hand.sqlite"
    assert main(["--quiet", "leaderboard", "add", str(out), "--db", str(hand), "--store", str(datasets)]) == 0
    assert ResultsStore(hand).results()[0].provenance == "reported"
    again = tmp_path / "again.sqlite"
    assert main(["--quiet", "leaderboard", "add", str(out), "--rescore", str(sub), "--db", str(again),
                 "--store", str(datasets)]) == 0
    assert ResultsStore(again).results()[0].provenance == "scored"
    # numbers that the submission does not give are refused, nothing recorded
    result["metrics"]["class_accuracy"] = 0.5
    out.write_text(json.dumps(result))
    capsys.readouterr()
    bad = tmp_path / "bad.sqlite"
    assert main(["--quiet", "leaderboard", "add", str(out), "--rescore", str(sub), "--db", str(bad),
                 "--store", str(datasets)]) == 2
    assert "other numbers" in capsys.readouterr().err
    assert not bad.exists() or not ResultsStore(bad).results()
