"""The task registry: every scoring task nyud knows, one module each.

Adding a task = writing one module here that defines a :class:`~nyud.metrics.tasks.spec.Task`
subclass and a module-level ``TASK`` instance, plus its section in docs/submission-format.md
and docs/metrics.md. Modules are discovered (``pkgutil``); nothing else lists tasks:

>>> from nyud.metrics.tasks import task_names, get_task
>>> task_names()[:3]
('semantic', 'instance', 'tree')
>>> get_task("support").headline
'support_type_aware'
"""

from __future__ import annotations

import importlib
import pkgutil
from functools import lru_cache

from nyud.metrics.tasks.spec import (
    Column,
    FrameFile,
    FrameInput,
    FrameProblem,
    Payload,
    Task,
    TaskOutput,
)

__all__ = ["Column", "FrameFile", "FrameInput", "FrameProblem", "Payload", "Task", "TaskOutput",
           "all_tasks", "get_task", "task_names"]

#: modules of this package that are not tasks
_HELPERS = frozenset({"spec", "readers"})


@lru_cache(maxsize=1)
def _registry() -> dict[str, Task]:
    found: list[Task] = []
    for info in pkgutil.iter_modules(__path__):
        if info.name in _HELPERS or info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        task = getattr(module, "TASK", None)
        if not isinstance(task, Task):
            raise TypeError(f"nyud.metrics.tasks.{info.name} defines no TASK (a Task instance)")
        found.append(task)
    found.sort(key=lambda t: (t.order, t.name))
    names = [t.name for t in found]
    if len(set(names)) != len(names):
        raise TypeError(f"two task modules declare the same task name: {names}")
    return {t.name: t for t in found}


def all_tasks() -> tuple[Task, ...]:
    """Every task, in listing order."""
    return tuple(_registry().values())


def task_names() -> tuple[str, ...]:
    """The task names, in listing order (the manifest's ``task`` values)."""
    return tuple(_registry())


def get_task(name: str) -> Task:
    """The task called ``name``.

    Raises
    ------
    nyud.errors.UserError
        For an unknown name, listing the known ones.
    """
    task = _registry().get(name)
    if task is None:
        from nyud.errors import UserError

        raise UserError("unknown task", field="task", expected=" | ".join(task_names()), got=name)
    return task
