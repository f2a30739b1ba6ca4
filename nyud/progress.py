"""Progress reporting for long-running work.

Library code wraps its loops in :func:`track`; whether a bar is shown is decided once by the
CLI (``--quiet`` turns it off) through :func:`set_enabled`. Bars go to stderr, so stdout stays
clean for machine-readable output.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

_enabled = False


def set_enabled(enabled: bool) -> None:
    """Show progress bars (the CLI enables them unless ``--quiet``)."""
    global _enabled
    _enabled = enabled


def is_enabled() -> bool:
    return _enabled


def track(iterable: Iterable[T], *, total: int | None = None, desc: str = "") -> Iterator[T]:
    """Iterate over ``iterable``, showing a progress bar on stderr when enabled."""
    if not _enabled or not sys.stderr.isatty() and not _force_bar():
        yield from iterable
        return
    from tqdm import tqdm

    yield from tqdm(iterable, total=total, desc=desc, file=sys.stderr, leave=False, dynamic_ncols=True)


def _force_bar() -> bool:
    # bars in non-terminal stderr (CI logs, pipes) only when asked: NYUD_PROGRESS=1
    import os

    return os.environ.get("NYUD_PROGRESS") == "1"
