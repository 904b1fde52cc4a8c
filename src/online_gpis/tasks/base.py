"""The task registry: task id -> lazily imported env factory.

>>> env = make_task("peg-t")                       # shipped layout, default PegConfig
>>> env = make_task("peg-t", layout="my.yaml")     # a user's layout file
>>> env = make_task("peg-u", max_steps=100)        # PegConfig override

Factories are named by string entry points (``"module:function"``) and imported only when a
task is made, so importing this module does not import PyBullet.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import gymnasium as gym


@dataclass(frozen=True)
class TaskSpec:
    """One registered task.

    Attributes:
        id: task id (``peg-u``).
        entry_point: ``"module:function"`` of the factory; called as
            ``factory(**kwargs, **call_kwargs)``.
        kwargs: default keyword arguments (plain values only), e.g. the layout name.
        description: one line for listings.
    """

    id: str
    entry_point: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    def __post_init__(self) -> None:
        if ":" not in self.entry_point:
            raise ValueError(f"task {self.id!r}: entry_point must be 'module:function'")
        for k, v in self.kwargs.items():
            if callable(v):
                raise ValueError(f"task {self.id!r}: kwargs[{k!r}] must be a plain value")

    def factory(self) -> Any:
        """Import and return the factory callable."""
        module, name = self.entry_point.split(":")
        return getattr(importlib.import_module(module), name)

    def __call__(self, **kwargs: Any) -> gym.Env:
        """Build the env; ``kwargs`` override :attr:`kwargs`."""
        return self.factory()(**{**self.kwargs, **kwargs})


_PEG = "online_gpis.tasks.peg.env:make_peg_env"

TASKS: dict[str, TaskSpec] = {
    "peg-u": TaskSpec("peg-u", _PEG, {"layout": "peg-u"}, "peg-in-hole, U-shaped cup at the hole"),
    "peg-i": TaskSpec("peg-i", _PEG, {"layout": "peg-i"}, "peg-in-hole, one bar before the hole"),
    "peg-t": TaskSpec("peg-t", _PEG, {"layout": "peg-t"}, "peg-in-hole, hole in a T's pocket"),
    "peg-empty": TaskSpec("peg-empty", _PEG, {"layout": "empty"}, "empty board (freespace data)"),
}


def make_task(
    task_id: str, layout: str | Path | Any | None = None, **config_overrides: Any
) -> gym.Env:
    """Build the env of ``task_id``.

    Args:
        task_id: one of :data:`TASKS`.
        layout: optional layout (shipped name, file path or ``Layout``) replacing the task's own.
        **config_overrides: passed to the factory (for the peg: ``PegConfig`` fields, or
            ``config=PegConfig(...)``).

    Raises:
        ValueError: unknown task id (the message lists the known ids).
    """
    if task_id not in TASKS:
        raise ValueError(f"unknown task {task_id!r}; known tasks: {sorted(TASKS)}")
    kwargs = dict(config_overrides)
    if layout is not None:
        kwargs["layout"] = layout
    return TASKS[task_id](**kwargs)
