"""Leaderboard speed: recording a result, and regenerating every table from a full store.

1. ``ResultsStore.add`` of one result with per-image metrics of 200 frames (400 rows): one
   transaction with ``executemany`` vs the obvious implementation, one autocommitted INSERT per
   row (each commit syncs the WAL), measured in the same run.
2. ``compute_tables`` (all 12 thesis tables) on a store of 600 results over 40 methods.

Run: ``.venv/bin/python -m pytest -q bench/bench_leaderboard.py --benchmark-only``.
"""

from __future__ import annotations

import itertools
import json
import sqlite3

import pytest

from nyud.leaderboard.store import ResultsStore
from nyud.leaderboard.tables import TABLES, compute_tables

FRAMES = 200
_counter = itertools.count()


class _AnyDataset:
    def open(self, name, version):
        return type("DS", (), {"content_hash": "sha256:bench"})()


def _result(method="support-lp", task="support", split_set="default", frames=FRAMES, value=0.5):
    per_image = {f"scene_{i // 10:04d}/d-{i}.0-{i}": {"support_type_agnostic": 0.5, "support_type_aware": 0.25}
                 for i in range(frames)}
    return {"schema": "nyud.result/1", "method": method, "config": {"run": next(_counter)}, "task": task,
            "dataset": {"name": "bench", "version": "1.0.0", "content_hash": "sha256:bench"},
            "split": "test", "split_set": split_set,
            "metrics": {"support_type_agnostic": value, "support_type_aware": value / 2,
                        "class_accuracy": value, "weighted_coverage": value, "unweighted_coverage": value},
            "per_image": per_image, "nyud_version": "0.1.0", "scored_at": "2026-01-01T00:00:00Z"}


def _naive_add(conn: sqlite3.Connection, result: dict) -> None:
    """The obvious way: one autocommitted INSERT per row."""
    cur = conn.execute("INSERT INTO results (digest, method, config, task, dataset_name, dataset_version, "
                       "dataset_hash, split, split_set, nyud_version, scored_at, recorded_at) "
                       "VALUES (?, ?, ?, ?, 'bench', '1.0.0', 'h', 'test', 'default', '0.1.0', 'x', 'x')",
                       (str(next(_counter)), result["method"], json.dumps(result["config"]), result["task"]))
    rid = cur.lastrowid
    for key, value in result["metrics"].items():
        conn.execute("INSERT INTO metrics (result_id, key, value) VALUES (?, ?, ?)", (rid, key, value))
    for frame, values in result["per_image"].items():
        for key, value in values.items():
            conn.execute("INSERT INTO per_image (result_id, frame_id, key, value) VALUES (?, ?, ?, ?)",
                         (rid, frame, key, value))


def test_add_one_transaction(benchmark, tmp_path):
    store = ResultsStore(tmp_path / "fast.sqlite", datasets=_AnyDataset())
    benchmark.pedantic(lambda: store.add(_result()), rounds=5, iterations=1)
    store.close()


def test_add_naive_row_by_row(benchmark, tmp_path):
    ResultsStore(tmp_path / "naive.sqlite").close()  # same schema, WAL, synchronous=FULL
    conn = sqlite3.connect(tmp_path / "naive.sqlite", isolation_level=None)
    conn.execute("PRAGMA synchronous = FULL")
    benchmark.pedantic(lambda: _naive_add(conn, _result()), rounds=3, iterations=1)
    conn.close()


@pytest.fixture(scope="module")
def full_store(tmp_path_factory):
    store = ResultsStore(tmp_path_factory.mktemp("lb") / "full.sqlite", datasets=_AnyDataset())
    methods = sorted({m for spec in TABLES for m in spec.methods})[:40]
    for method in methods:
        task = next(spec.task for spec in TABLES if method in spec.methods)
        for split in range(15):
            store.add(_result(method, task, f"split-{split}", frames=5, value=0.3 + 0.01 * split))
    yield store
    store.close()


def test_compute_all_tables(benchmark, full_store):
    tables = benchmark(lambda: compute_tables(full_store))
    assert len(tables) == len(TABLES) and full_store.count() == 600
