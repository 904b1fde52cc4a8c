"""Tasks: the registry (:mod:`online_gpis.tasks.base`) and the simulated environments."""

from online_gpis.tasks.base import TASKS, TaskSpec, make_task

# peg-random: the peg env on a generated board, one per seed (tasks/peg/random_layout.py); the
# same factory as the other peg tasks, its layout the name of board 0. Registered here, at the
# registry's first import, so every reader of TASKS (CLI, sweep, Gymnasium ids) sees it.
TASKS.setdefault(
    "peg-random",
    TaskSpec(
        "peg-random", "online_gpis.tasks.peg.env:make_peg_env", {"layout": "peg-random-0"},
        "peg-in-hole on a generated board per seed: 1-4 walls block the straight line",
        "online_gpis.tasks.peg.random_room",
    ),
)

__all__ = ["TASKS", "TaskSpec", "make_task"]
