"""Model state and cached values as arrays + JSON, never pickles: loading runs no code.

:func:`pack` turns a value into the bytes of one ``.npz`` archive and :func:`unpack` back:

- JSON values (None, bool, int, float, str), lists, tuples and dicts (any hashable JSON-able
  keys) become a JSON tree, stored as the uint8 array ``__tree__``;
- NumPy arrays (not object arrays) and NumPy scalars are stored as arrays;
- scikit-learn estimators are stored as skops bytes (skops is a secure format for them: it
  rebuilds only the types it is told to trust; here NumPy, SciPy and scikit-learn types);
- dataclass instances of nyud's own classes (``nyud.*``) are stored field by field and rebuilt
  by calling the class — code nyud ships, chosen by a name checked against the ``nyud.``
  namespace, never code from the file.

Anything else (a lambda, an open file, another library's object) raises ``TypeError`` when
packing: a value that cannot be stored safely is refused at save time, not at load time.
``np.load(..., allow_pickle=False)`` reads the archive, so a crafted file cannot unpickle.
The archive records the versions of NumPy, scikit-learn, skops and nyud that wrote it
(:func:`versions`).
"""

from __future__ import annotations

import dataclasses
import importlib
import io
import json
import math
import zipfile
from typing import Any

import numpy as np

from nyud.errors import InputFormatError

FORMAT = "nyud.packed/1"
TREE = "__tree__"
#: module prefixes whose types skops may rebuild
TRUSTED_PREFIXES = ("sklearn.", "numpy.", "scipy.", "builtins.", "collections.")


def versions() -> dict[str, str]:
    """The library versions that matter for reading packed state back."""
    import sklearn

    from nyud import __version__

    out = {"numpy": np.__version__, "scikit-learn": sklearn.__version__, "nyud": __version__}
    try:
        import skops

        out["skops"] = skops.__version__
    except ImportError:  # pragma: no cover - skops is a dependency
        pass
    return out


def _is_estimator(value: Any) -> bool:
    try:
        from sklearn.base import BaseEstimator
    except ImportError:  # pragma: no cover
        return False
    return isinstance(value, BaseEstimator)


class _Packer:
    def __init__(self) -> None:
        self.arrays: dict[str, np.ndarray] = {}

    def _store(self, prefix: str, array: np.ndarray) -> str:
        key = f"{prefix}{len(self.arrays)}"
        self.arrays[key] = array
        return key

    def encode(self, value: Any, where: str) -> Any:
        if value is None or isinstance(value, bool | str):
            return value
        if isinstance(value, int | np.integer) and not isinstance(value, np.bool_):
            return int(value)
        if isinstance(value, np.bool_):
            return bool(value)
        if isinstance(value, float | np.floating):
            value = float(value)
            return value if math.isfinite(value) else {"__float__": repr(value)}
        if isinstance(value, np.ndarray):
            if value.dtype.hasobject:
                raise TypeError(f"{where}: an object array cannot be stored without pickle")
            return {"__array__": self._store("a", value)}
        if isinstance(value, list):
            return [self.encode(v, f"{where}[{i}]") for i, v in enumerate(value)]
        if isinstance(value, tuple):
            return {"__tuple__": [self.encode(v, f"{where}[{i}]") for i, v in enumerate(value)]}
        if isinstance(value, dict):
            return {"__dict__": [[self.encode(k, f"{where} key"), self.encode(v, f"{where}[{k!r}]")]
                                 for k, v in value.items()]}
        if _is_estimator(value):
            raw = estimator_bytes(value)
            return {"__skops__": self._store("s", raw)}
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            cls = type(value)
            if not cls.__module__.startswith("nyud."):
                raise TypeError(f"{where}: only nyud's own dataclasses can be stored, not "
                                f"{cls.__module__}.{cls.__qualname__}")
            fields = {f.name: self.encode(getattr(value, f.name), f"{where}.{f.name}")
                      for f in dataclasses.fields(value)}
            return {"__dataclass__": f"{cls.__module__}:{cls.__qualname__}", "fields": fields}
        raise TypeError(f"{where}: a {type(value).__module__}.{type(value).__qualname__} cannot be "
                        "stored without pickle (use arrays, JSON values, nyud dataclasses or "
                        "scikit-learn estimators)")


def pack(value: Any, *, meta: dict | None = None) -> bytes:
    """The ``.npz`` bytes of ``value`` (see the module docstring); ``meta`` is stored beside it.

    Raises
    ------
    TypeError
        ``value`` holds something that cannot be stored without pickle.
    """
    from nyud.io import npz_bytes

    packer = _Packer()
    tree = packer.encode(value, "state")
    header = {"format": FORMAT, "versions": versions(), "meta": meta or {}, "value": tree}
    text = json.dumps(header, sort_keys=True, allow_nan=False).encode("utf-8")
    return npz_bytes({TREE: np.frombuffer(text, dtype=np.uint8), **packer.arrays})


class _Unpacker:
    def __init__(self, arrays: dict[str, np.ndarray], source: Any) -> None:
        self.arrays = arrays
        self.source = source

    def fail(self, message: str, field: str, **kw) -> None:
        raise InputFormatError(message, path=self.source, field=field, **kw)

    def array(self, key: Any, field: str) -> np.ndarray:
        if not isinstance(key, str) or key not in self.arrays:
            self.fail("refers to an array the file does not hold", field, expected="a stored array",
                      got=key)
        return self.arrays[key]

    def decode(self, node: Any, field: str) -> Any:
        if node is None or isinstance(node, bool | int | float | str):
            return node
        if isinstance(node, list):
            return [self.decode(v, f"{field}[{i}]") for i, v in enumerate(node)]
        if not isinstance(node, dict) or len(node) not in (1, 2):
            self.fail("not a packed value", field, expected="a tagged object", got=type(node).__name__)
        if "__float__" in node:
            text = node["__float__"]
            if text not in ("nan", "inf", "-inf"):
                self.fail("bad non-finite float", field, expected="nan | inf | -inf", got=text)
            return float(text)
        if "__array__" in node:
            return self.array(node["__array__"], field)
        if "__tuple__" in node:
            return tuple(self.decode(v, f"{field}[{i}]") for i, v in enumerate(node["__tuple__"]))
        if "__dict__" in node:
            out = {}
            for pair in node["__dict__"]:
                if not (isinstance(pair, list) and len(pair) == 2):
                    self.fail("a dict entry is [key, value]", field, got=pair)
                key = self.decode(pair[0], f"{field} key")
                if isinstance(key, list):
                    self.fail("a dict key must be hashable", field, got=key)
                out[key] = self.decode(pair[1], f"{field}[{key!r}]")
            return out
        if "__skops__" in node:
            return load_estimator(self.array(node["__skops__"], field).tobytes(), source=self.source,
                                  field=field)
        if "__dataclass__" in node:
            return self.dataclass(node, field)
        self.fail("unknown packed tag", field, got=sorted(node))

    def dataclass(self, node: dict, field: str) -> Any:
        name = node["__dataclass__"]
        module_name, _, qualname = str(name).partition(":")
        if not module_name.startswith("nyud.") or not qualname or "<" in qualname:
            self.fail("only nyud's own dataclasses are rebuilt", field, expected="nyud.<module>:<Class>",
                      got=name)
        try:
            obj: Any = importlib.import_module(module_name)
            for part in qualname.split("."):
                obj = getattr(obj, part)
        except (ImportError, AttributeError):
            self.fail("names a class this nyud does not have", field, got=name)
        if not (isinstance(obj, type) and dataclasses.is_dataclass(obj)):
            self.fail("names something that is not a dataclass", field, got=name)
        fields = node.get("fields")
        if not isinstance(fields, dict):
            self.fail("dataclass fields must be an object", field, got=type(fields).__name__)
        known = {f.name: f for f in dataclasses.fields(obj)}
        unknown = set(fields) - set(known)
        if unknown:
            self.fail("fields this code's class does not have", field, expected=sorted(known),
                      got=sorted(unknown))
        values = {k: self.decode(v, f"{field}.{k}") for k, v in fields.items()}
        init = {k: v for k, v in values.items() if known[k].init}
        try:
            instance = obj(**init)
        except (TypeError, ValueError) as exc:
            self.fail(f"cannot rebuild {qualname} ({exc})", field)
        for k, v in values.items():
            if not known[k].init:
                object.__setattr__(instance, k, v)
        return instance


def estimator_bytes(model: Any) -> np.ndarray:
    """A scikit-learn estimator as skops bytes (a uint8 array), the form :func:`load_estimator` reads."""
    import skops.io as sio

    return np.frombuffer(sio.dumps(model), dtype=np.uint8).copy()


def load_estimator(raw: bytes, *, source: Any = None, field: str = "estimator") -> Any:
    """A scikit-learn estimator from skops bytes, trusting only NumPy/SciPy/scikit-learn types."""
    import skops.io as sio

    try:
        untrusted = sio.get_untrusted_types(data=raw)
    except Exception as exc:  # noqa: BLE001 - a damaged skops file: any parser error
        raise InputFormatError(f"unreadable scikit-learn model ({type(exc).__name__}: {exc})",
                               path=source, field=field) from None
    refused = [t for t in untrusted if not t.startswith(TRUSTED_PREFIXES)]
    if refused:
        raise InputFormatError("the stored model names types that are not trusted (only NumPy, "
                               "SciPy and scikit-learn types are loaded)", path=source, field=field,
                               expected="sklearn/numpy/scipy types", got=refused[:5])
    try:
        return sio.loads(raw, trusted=untrusted)
    except Exception as exc:  # noqa: BLE001 - e.g. a scikit-learn version that cannot read it
        raise InputFormatError(f"the stored scikit-learn model cannot be read by this scikit-learn "
                               f"({type(exc).__name__}: {exc})", path=source, field=field) from None


def unpack(data: bytes, *, source: Any = None) -> tuple[Any, dict]:
    """``(value, header)`` from :func:`pack`'s bytes; the header holds ``versions`` and ``meta``.

    Raises
    ------
    InputFormatError
        Not such an archive, damaged, or holding something :func:`pack` never writes.
    """
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise InputFormatError(f"not a readable .npz of packed state ({type(exc).__name__}: {exc})",
                               path=source) from None
    raw = arrays.pop(TREE, None)
    if raw is None or raw.dtype != np.uint8 or raw.ndim != 1:
        raise InputFormatError("packed state lacks its JSON tree", path=source, field=TREE)
    try:
        header = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise InputFormatError(f"packed state's JSON tree is damaged ({type(exc).__name__})",
                               path=source, field=TREE) from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise InputFormatError("not nyud packed state (or a format this code cannot read)",
                               path=source, field="format", expected=FORMAT,
                               got=header.get("format") if isinstance(header, dict) else None)
    try:
        value = _Unpacker(arrays, source).decode(header.get("value"), "state")
    except RecursionError:
        raise InputFormatError("packed state is nested too deeply", path=source, field=TREE) from None
    return value, header
