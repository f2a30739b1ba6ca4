"""Results store: schema validation, round trip, migrations, transactions, concurrency."""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import sqlite3

import pytest
from test_leaderboard_fixtures import FIXTURE_HASH, FakeDatasetStore, make_result

from nyud.errors import DatasetError, NyudError, UserError, ValidationError
from nyud.leaderboard import store as store_module
from nyud.leaderboard.schema import validate_result
from nyud.leaderboard.store import MIGRATIONS, SCHEMA_VERSION, ResultsStore


@pytest.fixture
def db(tmp_path):
    with ResultsStore(tmp_path / "lb.sqlite", datasets=FakeDatasetStore()) as store:
        yield store


# -- schema validation ----------------------------------------------------------------------
@pytest.mark.parametrize("mutate, field", [
    (lambda r: r.update(schema="nyud.result/0"), "schema"),
    (lambda r: r.pop("method"), "method"),
    (lambda r: r.update(task="depth"), "task"),
    (lambda r: r["dataset"].pop("content_hash"), "dataset.content_hash"),
    (lambda r: r.update(dataset="fixture@1.0.0"), "dataset"),
    (lambda r: r.update(scored_at="yesterday"), "scored_at"),
    (lambda r: r.update(metrics={}), "metrics"),
    (lambda r: r["metrics"].update(support_type_aware=1.5), "metrics.support_type_aware"),
    (lambda r: r["metrics"].update(support_type_aware=float("nan")), "metrics.support_type_aware"),
    (lambda r: r["metrics"].update(support_type_aware="0.5"), "metrics.support_type_aware"),
    (lambda r: r["metrics"].update(confusion=[[1, 2], [3]]), "metrics.confusion"),
    (lambda r: r["metrics"].update(boundary_band_error={"wide": 0.1}), "metrics.boundary_band_error"),
    (lambda r: r.update(per_image={"f": 3}), "per_image.f"),
    (lambda r: r.update(config=[1]), "config"),
])
def test_validation_names_the_field(mutate, field):
    result = make_result()
    mutate(result)
    with pytest.raises(ValidationError) as info:
        validate_result(result, source="r.json")
    assert info.value.field == field
    assert "r.json" in str(info.value) and f"'{field}'" in str(info.value)


def test_validation_does_not_modify_input_and_defaults():
    result = make_result()
    del result["split_set"]
    before = json.dumps(result, sort_keys=True)
    normalised = validate_result(result)
    assert json.dumps(result, sort_keys=True) == before
    assert normalised["split_set"] == "default"


# -- round trip ------------------------------------------------------------------------------
def test_add_get_roundtrip_every_kind_of_metric(db):
    metrics = {"class_accuracy": 0.5, "pixel_accuracy": 0.75, "per_class_accuracy": [0.5, None, 1.0],
               "confusion": [[3, 1], [0, 4]], "mean_iou": 0.4, "fw_iou": 0.6}
    per_image = {"a/d-1": {"class_accuracy": 0.25, "pixel_accuracy": float("nan")},
                 "b/d-2": {"class_accuracy": 0.75, "pixel_accuracy": 0.5}}
    result = make_result("semantic-x", "semantic", metrics=metrics, per_image=per_image,
                         class_names=["wall", "floor", "bed"], config={"k": [1, 2]})
    result_id = db.add(result)
    stored = db.get(result_id)
    assert stored.method == "semantic-x" and stored.task == "semantic"
    assert stored.dataset == "fixture@1.0.0" and stored.dataset_hash == FIXTURE_HASH
    assert stored.config == {"k": [1, 2]}
    assert stored.metrics["confusion"] == [[3, 1], [0, 4]]
    assert stored.metrics["per_class_accuracy"] == [0.5, None, 1.0]
    assert stored.extra == {"class_names": ["wall", "floor", "bed"], "provenance": "reported"}
    back = db.per_image(result_id)
    assert back["b/d-2"] == {"class_accuracy": 0.75, "pixel_accuracy": 0.5}
    assert math.isnan(back["a/d-1"]["pixel_accuracy"])
    again = stored.to_result(back)
    assert again["metrics"] == metrics and again["class_names"] == ["wall", "floor", "bed"]


def test_adding_same_result_twice_is_idempotent(db):
    first = db.add(make_result())
    assert db.add(make_result()) == first
    assert db.count() == 1
    assert db.add(make_result(scored_at="2026-02-02T00:00:00Z")) != first


def test_list_filters_and_remove(db):
    a = db.add(make_result("support-lp"))
    b = db.add(make_result("structure-lp", "structure",
                           metrics={"structure_accuracy": 0.9, "structure_mean_class_accuracy": 0.8}))
    assert [r.id for r in db.results(task="support")] == [a]
    assert [r.id for r in db.results(dataset="fixture@1.0.0")] == [a, b]
    assert db.results(dataset="fixture@2.0.0") == []
    assert [r.id for r in db.results(dataset="fixture")] == [a, b]
    db.remove(a)
    assert [r.id for r in db.results()] == [b]
    assert db.per_image(a) == {}  # cascaded
    with pytest.raises(UserError, match="no such result"):
        db.remove(a)


# -- dataset check ---------------------------------------------------------------------------
def test_refuses_result_whose_hash_does_not_match(db):
    with pytest.raises(DatasetError) as info:
        db.add(make_result(content_hash="sha256:" + "00" * 32), source="bad.json")
    message = str(info.value)
    assert "dataset.content_hash" in message and "different build" in message and "bad.json" in message
    assert db.count() == 0


def test_refuses_unknown_dataset_version_and_names_known_ones(db):
    with pytest.raises(DatasetError, match=r"fixture@9\.9\.9.*known versions of 'fixture': 1\.0\.0"):
        db.add(make_result(version="9.9.9"))
    assert db.count() == 0


def test_check_can_be_switched_off(tmp_path):
    with ResultsStore(tmp_path / "x.sqlite", datasets=FakeDatasetStore({})) as store:
        assert store.add(make_result(), check_dataset=False) == 1


# -- migrations ------------------------------------------------------------------------------
def test_fresh_store_is_at_latest_schema(db):
    assert db.schema_version == SCHEMA_VERSION == MIGRATIONS[-1][0]
    assert db.integrity_ok()


def test_migrates_an_old_file_keeping_its_rows(tmp_path):
    path = tmp_path / "old.sqlite"
    conn = sqlite3.connect(path)
    conn.executescript(MIGRATIONS[0][2])
    conn.execute("PRAGMA user_version = 1")
    conn.execute("INSERT INTO results (digest, method, config, task, dataset_name, dataset_version, "
                 "dataset_hash, split, split_set, nyud_version, scored_at, recorded_at) VALUES "
                 "('d', 'support-lp', '{}', 'support', 'fixture', '1.0.0', 'h', 'test', 'default', "
                 "'0.0.9', '2025-01-01T00:00:00Z', '2025-01-01T00:00:00Z')")
    conn.execute("INSERT INTO metrics VALUES (1, 'support_type_aware', 0.5, NULL)")
    conn.commit()
    conn.close()
    with ResultsStore(path, datasets=FakeDatasetStore()) as store:
        assert store.schema_version == SCHEMA_VERSION
        (old,) = store.results()
        assert old.metrics == {"support_type_aware": 0.5} and old.extra == {}
        store.add(make_result())
        assert store.count() == 2


def test_refuses_a_file_from_a_newer_nyud(tmp_path):
    path = tmp_path / "new.sqlite"
    conn = sqlite3.connect(path)
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    conn.close()
    with pytest.raises(UserError, match="newer nyud"):
        ResultsStore(path)


def test_refuses_a_file_that_is_not_sqlite(tmp_path):
    path = tmp_path / "junk.sqlite"
    path.write_bytes(b"this is not a database" * 100)
    with pytest.raises(UserError, match="not a usable results store"):
        ResultsStore(path)
    assert path.read_bytes() == b"this is not a database" * 100


# -- transactions ----------------------------------------------------------------------------
def test_failure_mid_insert_leaves_store_as_it_was(db, monkeypatch):
    db.add(make_result("support-lp"))

    def explode(*args, **kwargs):
        raise RuntimeError("simulated crash while writing per-image rows")

    monkeypatch.setattr(store_module, "_insert_per_image", explode)
    with pytest.raises(RuntimeError, match="simulated crash"):
        db.add(make_result("support-classifier"))
    monkeypatch.undo()
    assert [r.method for r in db.results()] == ["support-lp"]
    counts = [db._conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0]
              for t in ("results", "metrics", "per_image")]
    assert counts == [1, 2, 2]
    db.add(make_result("support-classifier"))  # and the store still works
    assert [r.method for r in db.results()] == ["support-lp", "support-classifier"]


def _die_mid_insert(path: str) -> None:
    """Child process: start an add, then die (no cleanup at all) after the metrics rows."""
    def die(*args, **kwargs):
        os._exit(17)

    store_module._insert_per_image = die
    ResultsStore(path, datasets=FakeDatasetStore()).add(make_result("support-classifier"))


def test_process_killed_mid_insert_leaves_store_as_it_was(tmp_path):
    path = tmp_path / "lb.sqlite"
    with ResultsStore(path, datasets=FakeDatasetStore()) as store:
        store.add(make_result("support-lp"))
    child = multiprocessing.get_context("spawn").Process(target=_die_mid_insert, args=(str(path),))
    child.start()
    child.join(60)
    assert child.exitcode == 17
    with ResultsStore(path, datasets=FakeDatasetStore()) as store:
        assert store.integrity_ok()
        assert [r.method for r in store.results()] == ["support-lp"]
        assert store._conn.execute("SELECT COUNT(*) FROM metrics").fetchone()[0] == 2


def _add_many(path: str, worker: int, count: int) -> None:
    with ResultsStore(path, datasets=FakeDatasetStore(), timeout=120) as store:
        for i in range(count):
            per_image = {f"s/d-{k}": {"support_type_aware": k / 50} for k in range(50)}
            store.add(make_result(f"method-{worker}", metrics={"support_type_aware": i / count},
                                  per_image=per_image, split_set=f"split-{i}"))


def test_concurrent_writers_do_not_corrupt(tmp_path):
    path = tmp_path / "shared.sqlite"  # fresh: the writers also race to create the schema
    context = multiprocessing.get_context("spawn")
    workers = [context.Process(target=_add_many, args=(str(path), w, 8)) for w in range(4)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(120)
    assert [w.exitcode for w in workers] == [0, 0, 0, 0]
    with ResultsStore(path, datasets=FakeDatasetStore()) as store:
        assert store.integrity_ok()
        results = store.results()
        assert len(results) == 32
        assert sorted({r.method for r in results}) == [f"method-{w}" for w in range(4)]
        assert store._conn.execute("SELECT COUNT(*) FROM per_image").fetchone()[0] == 32 * 50


# -- against the real dataset store ------------------------------------------------------------
def _real_store(root):
    import numpy as np

    from nyud.records import Frame
    from nyud.store import DatasetStore

    store = DatasetStore(root)
    frame = Frame(rgb=np.zeros((4, 5, 3), np.uint8), depth=np.full((4, 5), 2.0, np.float32),
                  frame_id="room_0001/d-1.0-1", scene_id="room_0001", scene_type="room")
    with store.create("tiny", "1.0.0", names=("wall",)) as writer:
        writer.add_frame(frame)
        writer.set_splits({"default": {"train": [], "test": [frame.frame_id]}})
    return store


def test_checks_hash_against_real_dataset_store(tmp_path):
    datasets = _real_store(tmp_path / "datasets")
    real_hash = datasets.open("tiny", "1.0.0").content_hash
    with ResultsStore(tmp_path / "lb.sqlite", datasets=tmp_path / "datasets") as store:
        assert store.add(make_result(dataset="tiny", content_hash=real_hash)) == 1
        with pytest.raises(DatasetError, match="different build"):
            store.add(make_result(dataset="tiny", content_hash="sha256:" + "00" * 32))
        with pytest.raises(DatasetError, match=r"known versions of 'tiny': 1\.0\.0"):
            store.add(make_result(dataset="tiny", version="2.0.0", content_hash=real_hash))
        assert store.count() == 1


def test_a_failing_migration_is_rolled_back(tmp_path, monkeypatch):
    path = tmp_path / "lb.sqlite"
    with ResultsStore(path, datasets=FakeDatasetStore()) as store:
        store.add(make_result())
    broken = [*MIGRATIONS, (SCHEMA_VERSION + 1, "half-done",
                            "ALTER TABLE results ADD COLUMN note TEXT; SELECT no_such_function()")]
    monkeypatch.setattr(store_module, "MIGRATIONS", broken)
    monkeypatch.setattr(store_module, "SCHEMA_VERSION", SCHEMA_VERSION + 1)
    with pytest.raises(NyudError, match="migration to version 3 .*rolled back.*unchanged at version 2"):
        ResultsStore(path)
    monkeypatch.undo()
    with ResultsStore(path, datasets=FakeDatasetStore()) as store:
        assert store.schema_version == SCHEMA_VERSION and store.count() == 1
        columns = [row[1] for row in store._conn.execute("PRAGMA table_info(results)")]
        assert "note" not in columns
