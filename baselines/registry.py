"""Discover baselines through the ``nyud.baselines`` entry-point group.

Any installed distribution can add a method by declaring, in its ``pyproject.toml``::

    [project.entry-points."nyud.baselines"]
    my-method = "my_package.module:MyBaseline"

where ``MyBaseline`` subclasses :class:`nyud.baselines.interface.Baseline`. nyud's own methods
are registered the same way in nyud's ``pyproject.toml``.
"""

from __future__ import annotations

from importlib.metadata import entry_points

from nyud.baselines.interface import Baseline
from nyud.errors import UserError

GROUP = "nyud.baselines"

#: nyud's built-in methods; used only when the installed metadata predates their entry points
#: (an editable checkout not yet re-installed), so a fresh clone's CLI still lists them
BUILTIN = {
    "support-image-plane-rules": "nyud.baselines.support.methods:ImagePlaneRules",
    "support-structure-class-rules": "nyud.baselines.support.methods:StructureClassRules",
    "support-classifier": "nyud.baselines.support.methods:SupportClassifierBaseline",
    "support-lp": "nyud.baselines.support.methods:SupportLP",
    "structure-classifier": "nyud.baselines.support.methods:StructureClassifierBaseline",
    "structure-lp": "nyud.baselines.support.methods:StructureLP",
}


def _load_target(target: str):
    import importlib

    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def _targets() -> dict[str, object]:
    found: dict[str, object] = {name: target for name, target in BUILTIN.items()}
    for entry in entry_points(group=GROUP):
        found[entry.name] = entry
    return found


def available() -> list[str]:
    """Names of every registered baseline, sorted."""
    return sorted(_targets())


def get(name: str) -> type[Baseline]:
    """The baseline class registered as ``name``."""
    targets = _targets()
    if name not in targets:
        raise UserError("no such baseline", field="name", expected=f"one of {sorted(targets)}", got=name)
    target = targets[name]
    cls = _load_target(target) if isinstance(target, str) else target.load()
    if not (isinstance(cls, type) and issubclass(cls, Baseline)):
        raise UserError(f"entry point {name!r} of group {GROUP} is not a nyud Baseline class",
                        field=name, expected="a subclass of nyud.baselines.interface.Baseline",
                        got=repr(cls))
    return cls
