"""The results store: every scored result, in one SQLite file.

The default file is ``$NYUD_HOME/leaderboard.sqlite`` (``./datasets/leaderboard.sqlite`` when
``NYUD_HOME`` is unset); every command takes ``--db PATH``. One row of ``results`` per scored
result (method, config, task, dataset name/version/content hash, split, split set, nyud version,
times), one row of ``metrics`` per aggregate metric and one row of ``per_image`` per frame and
metric. Non-scalar metrics (confusion matrices, per-class lists, band-width curves) are kept as
JSON next to the numeric column.

Guarantees
----------
- **Transactional.** :meth:`ResultsStore.add` writes the result, its metrics and its per-image
  values inside one ``BEGIN IMMEDIATE`` transaction: if the process dies or raises half way,
  SQLite's journal rolls the partial write back and the store is exactly as it was.
- **Concurrent writers.** The file is in WAL mode with a busy timeout, and every write takes the
  write lock up front (``BEGIN IMMEDIATE``), so several ``nyud score --record`` processes adding at
  once queue up instead of failing or corrupting the file.
- **Versioned schema.** ``PRAGMA user_version`` holds the schema version; :data:`MIGRATIONS` are
  applied in order, each in its own transaction, when an older file is opened. A file written
  by a newer nyud (a higher version than this code knows) is refused rather than guessed at.
- **Idempotent adds.** A result is identified by the SHA-256 of its canonical JSON; adding the
  same result twice returns the id of the first copy.
- **Checked provenance.** A result whose dataset ``content_hash`` is not that of the dataset
  version it names (looked up in the dataset store, :class:`nyud.store.DatasetStore`) is refused.
"""

from __future__ import annotations

import hashlib
import json
import math
import sqlite3
from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from nyud.errors import DatasetError, DependencyError, NyudError, UserError
from nyud.leaderboard.schema import SCHEMA, validate_result

#: the top-level fields of a result that have their own columns; any other field is kept in
#: ``results.extra`` (JSON) and given back unchanged
CORE_FIELDS = ("schema", "method", "config", "task", "dataset", "split", "split_set",
               "metrics", "per_image", "nyud_version", "scored_at")

#: ordered schema migrations: (version reached, what it does, SQL)
MIGRATIONS: list[tuple[int, str, str]] = [
    (1, "results, aggregate metrics and per-image metrics", """
        CREATE TABLE results (
            id              INTEGER PRIMARY KEY AUTOINCREMENT,
            digest          TEXT NOT NULL UNIQUE,
            method          TEXT NOT NULL,
            config          TEXT NOT NULL,
            task            TEXT NOT NULL,
            dataset_name    TEXT NOT NULL,
            dataset_version TEXT NOT NULL,
            dataset_hash    TEXT NOT NULL,
            split           TEXT NOT NULL,
            split_set       TEXT NOT NULL,
            nyud_version    TEXT NOT NULL,
            scored_at       TEXT NOT NULL,
            recorded_at     TEXT NOT NULL
        );
        CREATE TABLE metrics (
            result_id  INTEGER NOT NULL REFERENCES results(id) ON DELETE CASCADE,
            key        TEXT NOT NULL,
            value      REAL,
            value_json TEXT,
            PRIMARY KEY (result_id, key)
        );
        CREATE TABLE per_image (
            result_id  INTEGER NOT NULL REFERENCES results(id) ON DELETE CASCADE,
            frame_id   TEXT NOT NULL,
            key        TEXT NOT NULL,
            value      REAL,
            value_json TEXT,
            PRIMARY KEY (result_id, frame_id, key)
        );
    """),
    (2, "keep extra top-level result fields (class names, submission info); lookup indexes", """
        ALTER TABLE results ADD COLUMN extra TEXT NOT NULL DEFAULT '{}';
        CREATE INDEX results_by_task ON results (task, dataset_name, dataset_version);
        CREATE INDEX results_by_method ON results (method);
    """),
]
SCHEMA_VERSION = MIGRATIONS[-1][0]


def default_db_path() -> Path:
    """``$NYUD_HOME/leaderboard.sqlite`` (``./datasets/leaderboard.sqlite`` without NYUD_HOME)."""
    from nyud.cli.common import default_store_root

    return default_store_root() / "leaderboard.sqlite"


@dataclass
class StoredResult:
    """One result as held by the store (``per_image`` is loaded on demand)."""

    id: int
    method: str
    config: dict
    task: str
    dataset_name: str
    dataset_version: str
    dataset_hash: str
    split: str
    split_set: str
    nyud_version: str
    scored_at: str
    recorded_at: str
    metrics: dict[str, Any]
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def dataset(self) -> str:
        return f"{self.dataset_name}@{self.dataset_version}"

    @property
    def provenance(self) -> str:
        """``"scored"`` (computed by ``nyud score``: recorded with ``--record`` or re-scored by
        ``nyud leaderboard add --rescore``) or ``"reported"`` (added by hand)."""
        return self.extra.get("provenance", "reported")

    @property
    def submission_sha256(self) -> str | None:
        sub = self.extra.get("submission")
        return sub.get("sha256") if isinstance(sub, dict) else None

    def to_result(self, per_image: dict | None = None) -> dict:
        """The result in its ``nyud.result/1`` JSON form."""
        return {
            "schema": SCHEMA, "method": self.method, "config": self.config, "task": self.task,
            "dataset": {"name": self.dataset_name, "version": self.dataset_version,
                        "content_hash": self.dataset_hash},
            "split": self.split, "split_set": self.split_set, "metrics": self.metrics,
            "per_image": per_image or {}, "nyud_version": self.nyud_version,
            "scored_at": self.scored_at, **self.extra,
        }


def result_digest(result: dict) -> str:
    """SHA-256 of the canonical JSON of a (validated) result: its identity in the store.

    How the result reached the store (``provenance``: scored here or reported) is not part of
    its identity: the same result added twice, once scored and once by hand, is one result.
    """
    identity = {k: v for k, v in result.items() if k != "provenance"}
    canonical = json.dumps(identity, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


def _encode(value: Any) -> tuple[float | None, str | None]:
    """A metric value as ``(number column, JSON column)``: NaN -> NULL, None -> JSON null."""
    if isinstance(value, bool):
        return float(value), None
    if isinstance(value, int | float):
        return (None if math.isnan(value) else float(value)), None
    return None, json.dumps(value, allow_nan=True)  # lists, dicts, and None (as "null")


def _decode(number: float | None, text: str | None) -> Any:
    if text is not None:
        return json.loads(text)
    return math.nan if number is None else number


class ResultsStore:
    """A SQLite results store.

    Parameters
    ----------
    path
        The SQLite file (created with the latest schema if missing); default
        :func:`default_db_path`.
    datasets
        Where to check dataset content hashes: a :class:`nyud.store.DatasetStore` (or any object
        with ``open(name, version) -> ds`` giving ``ds.content_hash``), a dataset store root
        path, or ``None`` for the default root (``$NYUD_HOME`` or ``./datasets``).
    timeout
        Seconds to wait for another writer's lock before giving up.

    Examples
    --------
    >>> store = ResultsStore("leaderboard.sqlite")          # doctest: +SKIP
    >>> result_id = store.add(json.load(open("result.json")))  # doctest: +SKIP
    """

    def __init__(self, path: str | Path | None = None, *, datasets: Any = None,
                 timeout: float = 60.0) -> None:
        self.path = Path(path) if path is not None else default_db_path()
        self._datasets = datasets
        if self.path.is_dir():
            raise UserError("the results store must be a file, not a folder", path=self.path,
                            expected="a .sqlite file", got="a directory")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._conn = sqlite3.connect(self.path, timeout=timeout, isolation_level=None)
        try:
            self._conn.execute(f"PRAGMA busy_timeout = {int(timeout * 1000)}")
            self._conn.execute("PRAGMA journal_mode = WAL")
            self._conn.execute("PRAGMA synchronous = FULL")
            self._conn.execute("PRAGMA foreign_keys = ON")
            self._migrate()
        except sqlite3.DatabaseError as exc:
            self._conn.close()
            raise UserError(f"not a usable results store: {exc}", path=self.path) from None
        except BaseException:
            self._conn.close()
            raise

    # -- lifecycle -------------------------------------------------------------------------
    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> ResultsStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def schema_version(self) -> int:
        return int(self._conn.execute("PRAGMA user_version").fetchone()[0])

    def _migrate(self, target: int | None = None) -> None:
        target = SCHEMA_VERSION if target is None else target
        current = self.schema_version
        if current > SCHEMA_VERSION:
            raise UserError("results store written by a newer nyud", path=self.path,
                            field="schema version", expected=f"<= {SCHEMA_VERSION}", got=current)
        for version, what, sql in MIGRATIONS:
            if version > target:
                break
            if version <= current:
                continue
            self._conn.execute("BEGIN IMMEDIATE")
            try:
                # another process may have migrated while we waited for the lock
                if self.schema_version >= version:
                    self._conn.execute("COMMIT")
                    continue
                for statement in _statements(sql):
                    self._conn.execute(statement)
                self._conn.execute(f"PRAGMA user_version = {version}")
                self._conn.execute("COMMIT")
            except sqlite3.DatabaseError as exc:
                self._conn.execute("ROLLBACK")
                raise NyudError(f"schema migration to version {version} ({what}) failed and was "
                                f"rolled back; the store is unchanged at version {current}: {exc}",
                                path=self.path) from None
            except BaseException:
                self._conn.execute("ROLLBACK")
                raise
            current = version

    # -- writing ---------------------------------------------------------------------------
    def add(self, result: dict, *, check_dataset: bool = True, source: Any = None) -> int:
        """Validate and record one result; returns its id.

        Parameters
        ----------
        result
            A ``nyud.result/1`` record (not modified).
        check_dataset
            Refuse the result unless its dataset version exists in the dataset store with the
            same content hash. Only switch off for stores kept apart from their datasets.
        source
            The file the result came from, named in error messages.

        Raises
        ------
        ValidationError
            The record does not follow the schema (the message names the field).
        DatasetError
            Its dataset version is unknown or has another content hash.
        """
        record = validate_result(result, source=source)
        if check_dataset:
            self.check_dataset(record, source=source)
        digest = result_digest(record)
        conn = self._conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            row = conn.execute("SELECT id, extra FROM results WHERE digest = ?", (digest,)).fetchone()
            if row is not None:
                # a result scored here stays so; a reported one becomes scored once re-scored
                extra = json.loads(row[1]) if row[1] else {}
                if record.get("provenance") == "scored" and extra.get("provenance") != "scored":
                    extra["provenance"] = "scored"
                    conn.execute("UPDATE results SET extra = ? WHERE id = ?", (json.dumps(extra), row[0]))
                    conn.execute("COMMIT")
                else:
                    conn.execute("ROLLBACK")
                return int(row[0])
            result_id = _insert_result_row(conn, record, digest)
            _insert_metrics(conn, result_id, record["metrics"])
            _insert_per_image(conn, result_id, record["per_image"])
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        return result_id

    def remove(self, result_id: int) -> None:
        """Delete a result with its metrics; unknown ids are an error."""
        conn = self._conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            deleted = conn.execute("DELETE FROM results WHERE id = ?", (int(result_id),)).rowcount
            if not deleted:
                raise UserError("no such result in the store", path=self.path, field="id",
                                expected="an id shown by `nyud leaderboard list`", got=result_id)
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise

    def check_dataset(self, record: dict, *, source: Any = None) -> None:
        """Raise :class:`DatasetError` unless the result's dataset version is known with its hash."""
        dataset = record["dataset"]
        name, version, claimed = dataset["name"], dataset["version"], dataset["content_hash"]
        store = self._dataset_store()
        where = getattr(store, "root", None)
        try:
            ds = store.open(name, version)
        except NyudError as exc:
            known = _known_versions(store, name)
            raise DatasetError(
                f"the result is for dataset {name}@{version}, which the dataset store "
                f"{where or ''} does not hold ({exc}); known versions of {name!r}: "
                f"{', '.join(known) or 'none'}", path=source, field="dataset.version") from None
        actual = getattr(ds, "content_hash", None)
        if actual != claimed:
            raise DatasetError(
                f"the result was scored against a different build of {name}@{version}: its "
                f"content hash does not match the dataset store's", path=source,
                field="dataset.content_hash", expected=actual, got=claimed)

    def _dataset_store(self) -> Any:
        datasets = self._datasets
        # a store object (anything with open(name, version)); note a Path also has .open
        if datasets is not None and not isinstance(datasets, str | Path):
            return datasets
        try:
            from nyud.store import DatasetStore
        except ImportError:
            raise DependencyError("cannot check the result's dataset: nyud.store is not "
                                  "available in this installation") from None
        if datasets is None:
            from nyud.cli.common import default_store_root

            datasets = default_store_root()
        self._datasets = DatasetStore(Path(datasets))
        return self._datasets

    # -- reading ---------------------------------------------------------------------------
    def get(self, result_id: int) -> StoredResult:
        found = self._select("WHERE r.id = ?", (int(result_id),))
        if not found:
            raise UserError("no such result in the store", path=self.path, field="id",
                            expected="an id shown by `nyud leaderboard list`", got=result_id)
        return found[0]

    def results(self, *, task: str | None = None, dataset: str | None = None,
                method: str | None = None, split: str | None = None) -> list[StoredResult]:
        """Stored results, oldest first, filtered by task, dataset (``NAME`` or
        ``NAME@VERSION``), method and split."""
        clauses, params = [], []
        if task:
            clauses.append("r.task = ?")
            params.append(task)
        if dataset:
            name, _, version = dataset.partition("@")
            clauses.append("r.dataset_name = ?")
            params.append(name)
            if version and version != "latest":
                clauses.append("r.dataset_version = ?")
                params.append(version)
        if method:
            clauses.append("r.method = ?")
            params.append(method)
        if split:
            clauses.append("r.split = ?")
            params.append(split)
        where = ("WHERE " + " AND ".join(clauses)) if clauses else ""
        return self._select(where, tuple(params))

    def per_image(self, result_id: int) -> dict[str, dict[str, Any]]:
        """``{frame_id: {metric key: value}}`` of one result."""
        out: dict[str, dict[str, Any]] = {}
        rows = self._conn.execute(
            "SELECT frame_id, key, value, value_json FROM per_image WHERE result_id = ? "
            "ORDER BY frame_id, key", (int(result_id),))
        for frame_id, key, number, text in rows:
            out.setdefault(frame_id, {})[key] = _decode(number, text)
        return out

    def count(self) -> int:
        return int(self._conn.execute("SELECT COUNT(*) FROM results").fetchone()[0])

    def integrity_ok(self) -> bool:
        """SQLite's own ``PRAGMA integrity_check`` plus foreign keys."""
        ok = self._conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        return ok and not self._conn.execute("PRAGMA foreign_key_check").fetchall()

    def _select(self, where: str, params: tuple) -> list[StoredResult]:
        conn = self._conn
        rows = conn.execute(
            "SELECT r.id, r.method, r.config, r.task, r.dataset_name, r.dataset_version, "
            "r.dataset_hash, r.split, r.split_set, r.nyud_version, r.scored_at, r.recorded_at, "
            f"r.extra FROM results r {where} ORDER BY r.id", params).fetchall()
        if not rows:
            return []
        ids = [row[0] for row in rows]
        metrics: dict[int, dict[str, Any]] = {i: {} for i in ids}
        for chunk in _chunks(ids, 500):
            marks = ",".join("?" * len(chunk))
            for result_id, key, number, text in conn.execute(
                    f"SELECT result_id, key, value, value_json FROM metrics "
                    f"WHERE result_id IN ({marks}) ORDER BY result_id, key", chunk):
                metrics[result_id][key] = _decode(number, text)
        return [StoredResult(id=row[0], method=row[1], config=json.loads(row[2]), task=row[3],
                             dataset_name=row[4], dataset_version=row[5], dataset_hash=row[6],
                             split=row[7], split_set=row[8], nyud_version=row[9],
                             scored_at=row[10], recorded_at=row[11], metrics=metrics[row[0]],
                             extra=json.loads(row[12]))
                for row in rows]


# The three insert steps of ResultsStore.add, as module functions so tests can make one of
# them fail (or kill the process) half way through a transaction.
def _insert_result_row(conn: sqlite3.Connection, record: dict, digest: str) -> int:
    dataset = record["dataset"]
    extra = {key: value for key, value in record.items() if key not in CORE_FIELDS}
    cursor = conn.execute(
        "INSERT INTO results (digest, method, config, task, dataset_name, dataset_version, "
        "dataset_hash, split, split_set, nyud_version, scored_at, recorded_at, extra) "
        "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (digest, record["method"], json.dumps(record["config"], sort_keys=True), record["task"],
         dataset["name"], dataset["version"], dataset["content_hash"], record["split"],
         record["split_set"], record["nyud_version"], record["scored_at"],
         datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z"),
         json.dumps(extra, sort_keys=True)))
    return int(cursor.lastrowid)


def _insert_metrics(conn: sqlite3.Connection, result_id: int, metrics: dict) -> None:
    conn.executemany("INSERT INTO metrics (result_id, key, value, value_json) VALUES (?, ?, ?, ?)",
                     [(result_id, key, *_encode(value)) for key, value in metrics.items()])


def _insert_per_image(conn: sqlite3.Connection, result_id: int, per_image: dict) -> None:
    conn.executemany(
        "INSERT INTO per_image (result_id, frame_id, key, value, value_json) VALUES (?, ?, ?, ?, ?)",
        ((result_id, frame_id, key, *_encode(value))
         for frame_id, values in per_image.items() for key, value in values.items()))


def _statements(sql: str) -> Iterable[str]:
    return (part.strip() for part in sql.split(";") if part.strip())


def _chunks(items: list, size: int) -> Iterable[list]:
    for start in range(0, len(items), size):
        yield items[start:start + size]


def _known_versions(store: Any, name: str) -> list[str]:
    try:
        return list(store.versions(name))
    except Exception:  # noqa: BLE001 - only used to enrich an error message
        return []
