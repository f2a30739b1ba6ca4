"""Discover baselines through the ``nyud.baselines`` entry-point group.

Any installed distribution can add a method by declaring, in its ``pyproject.toml``::

    [project.entry-points."nyud.baselines"]
    my-method = "my_package.module:MyBaseline"

where ``MyBaseline`` subclasses :class:`nyud.baselines.interface.Baseline`. nyud's own methods
are registered the same way in nyud's ``pyproject.toml`` (re-run ``pip install -e .`` after
adding one to an editable checkout, so the installed metadata lists it).
"""

from __future__ import annotations

from importlib.metadata import entry_points

from nyud.baselines.interface import Baseline
from nyud.errors import UserError

GROUP = "nyud.baselines"

def _targets() -> dict:
    return {entry.name: entry for entry in entry_points(group=GROUP)}


def available() -> list[str]:
    """Names of every registered baseline, sorted."""
    return sorted(_targets())


def get(name: str) -> type[Baseline]:
    """The baseline class registered as ``name``."""
    targets = _targets()
    if name not in targets:
        raise UserError("no such baseline", field="name", expected=f"one of {sorted(targets)}", got=name)
    cls = targets[name].load()
    if not (isinstance(cls, type) and issubclass(cls, Baseline)):
        raise UserError(f"entry point {name!r} of group {GROUP} is not a nyud Baseline class",
                        field=name, expected="a subclass of nyud.baselines.interface.Baseline",
                        got=repr(cls))
    return cls
