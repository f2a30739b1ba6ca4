"""Damaged model artifacts raise InputFormatError naming the file and the field."""

from __future__ import annotations

import json
import pickle
import zipfile

import pytest

from nyud.baselines import artifacts
from nyud.baselines.interface import DatasetInfo
from nyud.errors import InputFormatError
from tests.baseline_fixtures import ConstantConfig, ConstantStructure


@pytest.fixture
def members(tmp_path):
    """The members of a good artifact, as ``{name: bytes}``."""
    model = ConstantStructure(ConstantConfig(k=3))
    model.value = 4
    model.trained_on = DatasetInfo(name="toy", version="1.0.0", content_hash="sha256:" + "ab" * 32)
    artifacts.save(model, tmp_path / "good.zip")
    with zipfile.ZipFile(tmp_path / "good.zip") as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def _write(path, members):
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return path


def _meta(members, **changes):
    meta = json.loads(members["artifact.json"])
    for key, value in changes.items():
        if value is None:
            del meta[key]
        else:
            meta[key] = value
    return {**members, "artifact.json": json.dumps(meta)}


def _fails(path, field):
    with pytest.raises(InputFormatError) as info:
        artifacts.load(path, expected=ConstantStructure)
    assert info.value.path == str(path) and info.value.field == field, str(info.value)
    return info.value


def test_good_artifact_loads(tmp_path, members):
    model = artifacts.load(_write(tmp_path / "m.zip", members), expected=ConstantStructure)
    assert model.value == 4 and model.config.k == 3 and model.trained_on.name == "toy"


def test_missing_state(tmp_path, members):
    del members["state.npz"]
    _fails(_write(tmp_path / "m.zip", members), "state.npz")


def test_missing_artifact_json(tmp_path, members):
    del members["artifact.json"]
    _fails(_write(tmp_path / "m.zip", members), "artifact.json")


@pytest.mark.parametrize("document", [[1, 2], "text", 3, None])
def test_artifact_json_not_an_object(tmp_path, members, document):
    error = _fails(_write(tmp_path / "m.zip", {**members, "artifact.json": json.dumps(document)}),
                   "artifact.json")
    assert "JSON object" in str(error)


def test_artifact_json_not_json(tmp_path, members):
    _fails(_write(tmp_path / "m.zip", {**members, "artifact.json": b"{\xff nope"}), "artifact.json")


@pytest.mark.parametrize("key", ["method", "task", "state_version", "config", "dataset"])
def test_artifact_json_missing_key(tmp_path, members, key):
    _fails(_write(tmp_path / "m.zip", _meta(members, **{key: None})), key)


@pytest.mark.parametrize(("key", "value"), [("config", [1]), ("dataset", "toy"), ("method", 5)])
def test_artifact_json_key_of_wrong_type(tmp_path, members, key, value):
    _fails(_write(tmp_path / "m.zip", _meta(members, **{key: value})), key)


def test_artifact_config_unknown_key(tmp_path, members):
    _fails(_write(tmp_path / "m.zip", _meta(members, config={"nope": 1})), "config.nope")


@pytest.mark.parametrize("data", [b"not an npz", pickle.dumps({"value": 4}), b""])
def test_state_not_packed(tmp_path, members, data):
    _fails(_write(tmp_path / "m.zip", {**members, "state.npz": data}), "state.npz")


def test_state_of_another_shape(tmp_path, members):
    from nyud.baselines.serialization import pack

    _fails(_write(tmp_path / "m.zip", {**members, "state.npz": pack({"other": 1})}), "state.npz")


class _Boom:
    """Unpickling this object would create a file: proof that code ran."""

    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (open, (str(self.target), "w"))


def test_pickle_artifacts_are_refused_without_unpickling(tmp_path, members):
    marker = tmp_path / "code-ran"
    meta = json.loads(members["artifact.json"])
    meta["schema"] = "nyud.baseline-model/1"
    old = {"artifact.json": json.dumps(meta), "state.pkl": pickle.dumps(_Boom(marker))}
    error = _fails(_write(tmp_path / "old.zip", old), "schema")
    assert "pickle" in str(error) and not marker.exists()
    # a pickle smuggled in as state.npz (np.load would need allow_pickle) is refused too
    npz_pickle = {**members, "state.npz": pickle.dumps(_Boom(marker))}
    _fails(_write(tmp_path / "m.zip", npz_pickle), "state.npz")
    assert not marker.exists()


def test_object_array_in_state_is_refused(tmp_path, members):
    import io

    import numpy as np

    buffer = io.BytesIO()
    np.savez(buffer, __tree__=np.frombuffer(b"{}", np.uint8), a0=np.array([_Boom(tmp_path / "x")], object))
    _fails(_write(tmp_path / "m.zip", {**members, "state.npz": buffer.getvalue()}), "state.npz")
    assert not (tmp_path / "x").exists()


def test_artifact_records_library_versions(members):
    import numpy as np
    import sklearn

    meta = json.loads(members["artifact.json"])
    assert meta["schema"] == "nyud.baseline-model/2" and "state.pkl" not in members
    assert meta["versions"]["numpy"] == np.__version__
    assert meta["versions"]["scikit-learn"] == sklearn.__version__


def test_not_a_zip(tmp_path):
    path = tmp_path / "m.zip"
    path.write_bytes(b"PK\x03\x04 truncated")
    _fails(path, "zip")
    with pytest.raises(InputFormatError, match="not found"):
        artifacts.load(tmp_path / "absent.zip", expected=ConstantStructure)
