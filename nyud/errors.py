"""Typed exceptions of nyud.

Library code raises these (never ``sys.exit``, ``print`` or ``assert`` on user input); the CLI
turns them into one-line messages on stderr and an exit code (:attr:`NyudError.exit_code`).

Every error can name *where* the problem is (``path``, ``frame``, ``field``) and *what* was
wrong (``expected`` vs ``got``); :meth:`NyudError.__str__` composes them into one line such as::

    scenes/bedroom_0001/d-12.5-1.pgm: field 'header': expected b'P5 640 480 65535\\n', got b'P5 64'
"""

from __future__ import annotations

from typing import Any


class NyudError(Exception):
    """Base class of every error nyud raises on purpose.

    Parameters
    ----------
    message
        What went wrong, in words.
    path
        The file or folder concerned, if any.
    frame
        The frame id concerned, if any.
    field
        The field, key, variable or column concerned, if any.
    expected, got
        What was expected and what was found (rendered with ``repr`` when not strings).
    """

    #: process exit code the CLI uses for this error (2 = the user's fault, 1 = ours/internal)
    exit_code = 1

    def __init__(
        self,
        message: str = "",
        *,
        path: Any = None,
        frame: str | None = None,
        field: str | None = None,
        expected: Any = None,
        got: Any = None,
    ) -> None:
        self.message = message
        self.path = None if path is None else str(path)
        self.frame = frame
        self.field = field
        self.expected = expected
        self.got = got
        super().__init__(str(self))

    def __str__(self) -> str:
        where = []
        if self.path:
            where.append(self.path)
        if self.frame:
            where.append(f"frame {self.frame}")
        if self.field:
            where.append(f"field '{self.field}'")
        text = ": ".join(where + ([self.message] if self.message else []))
        if self.expected is not None or self.got is not None:
            text += f" (expected {_show(self.expected)}, got {_show(self.got)})"
        return text


def _show(value: Any) -> str:
    return value if isinstance(value, str) else repr(value)


class UserError(NyudError):
    """A problem with what the user gave us: a path, a file, an option, a submission."""

    exit_code = 2


class InputFormatError(UserError):
    """A file exists but its content is not what its format requires (corrupt, truncated, ...)."""


class ValidationError(UserError):
    """A record violates an invariant (shapes, dtypes, ranges, references between fields)."""


class DatasetError(UserError):
    """A dataset or dataset version is missing, immutable, or does not verify."""


class SubmissionError(UserError):
    """A submission for ``nyud score`` is malformed; ``problems`` lists every problem found."""

    def __init__(self, message: str = "", *, problems: list[str] | None = None, **kwargs: Any):
        self.problems = list(problems or [])
        super().__init__(message, **kwargs)


class DependencyError(UserError):
    """An optional dependency or device is missing; the message says what to install."""
