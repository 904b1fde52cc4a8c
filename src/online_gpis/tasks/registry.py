"""The task registry: one list of tasks, each a *room* that owns everything task-specific.

>>> env = make_task("peg-t")                       # shipped layout, default PegConfig
>>> env = make_task("peg-t", layout="my.yaml")     # a user's layout file
>>> room = task_room("rope")                       # the rope's binding and figures

A :class:`TaskSpec` names its env factory and its room by string entry points, imported only
when used, so importing this module imports no simulator. A room holds task facts only, the
settings each method runs with on the task (its Table II column) being
:mod:`online_gpis.settings`'s. A room is a module with

* ``bind(cfg) -> TaskBinding``: the env and what a controller needs from it (nominal dynamics,
  component map, goal components, camera, scene point cloud, proprioception);
* ``plot_episode(path, record) -> list[Path]``: the task's figures of one episode;
* optionally ``validate(cfg)``: check the task's own options (raise ``ConfigError``) before a run
  starts or writes anything.

The types a room returns are in :mod:`online_gpis.tasks.base`; a room imports those, never this
registry (which names the rooms), so the two do not import each other. The experiment loop
(``experiments/run.py``) and the CLI know no task by name: they read this registry.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import gymnasium as gym


@dataclass(frozen=True)
class TaskSpec:
    """One registered task.

    Attributes:
        id: task id (``peg-u``).
        entry_point: ``"module:function"`` of the env factory; called as
            ``factory(**kwargs, **call_kwargs)``.
        kwargs: default keyword arguments (plain values only), e.g. the layout name.
        description: one line for listings.
        room: the module that owns the task's defaults, binding and figures (``None``: an
            env-only task, e.g. the empty board used to collect free-space data).
    """

    id: str
    entry_point: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    room: str | None = None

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
_PEG_ROOM = "online_gpis.tasks.peg.room"

TASKS: dict[str, TaskSpec] = {
    "peg-u": TaskSpec("peg-u", _PEG, {"layout": "peg-u"}, "peg-in-hole, U-shaped cup at the hole", _PEG_ROOM),
    "peg-i": TaskSpec("peg-i", _PEG, {"layout": "peg-i"}, "peg-in-hole, one bar before the hole", _PEG_ROOM),
    "peg-t": TaskSpec("peg-t", _PEG, {"layout": "peg-t"}, "peg-in-hole, hole in a T's pocket", _PEG_ROOM),
    "peg-empty": TaskSpec("peg-empty", _PEG, {"layout": "empty"}, "empty board (freespace data)"),
    # the peg env on a generated board per seed (tasks/peg/random_layout.py); its own room picks
    # the board of the run's seed, this layout is board 0 (for make_task and Gymnasium)
    "peg-random": TaskSpec(
        "peg-random", _PEG, {"layout": "peg-random-0"},
        "peg-in-hole on a generated board per seed: 1-4 walls block the straight line",
        "online_gpis.tasks.peg.random_room",
    ),
    "rope": TaskSpec(
        "rope", "online_gpis.tasks.rope.env:make_rope_env", {},
        "two-armed robot pulls a rope from under a partly occluded hook (MuJoCo)",
        "online_gpis.tasks.rope.room",
    ),
    "point": TaskSpec(
        "point", "online_gpis.tasks.point:make_point_env", {},
        "simulator-free planar point among walls (tests, quick experiments)", "online_gpis.tasks.point",
    ),
}


def runnable_tasks() -> tuple[str, ...]:
    """The ids of the tasks that have a room (can be run with a controller)."""
    return tuple(t for t, s in TASKS.items() if s.room is not None)


def task_room(task_id: str) -> ModuleType:
    """Import the room of ``task_id`` (see the module doc); unknown ids name the known ones."""
    spec = TASKS.get(task_id)
    if spec is None or spec.room is None:
        raise ValueError(f"unknown task {task_id!r}; known tasks: {list(runnable_tasks())}")
    return importlib.import_module(spec.room)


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
