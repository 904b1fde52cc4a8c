"""The rope task (paper IV.B) in MuJoCo: a two-armed robot lifts a rope out from under a hook.

The configs import no simulator; MuJoCo is imported when the env, robot or data modules are
first used (the names below other than the configs load on first access). Offscreen rendering
uses ``MUJOCO_GL`` (set to ``egl`` here unless already set, which must happen before MuJoCo is
first imported).
"""

import os
from importlib import import_module
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

from online_gpis.tasks.rope.config import RobotConfig, RopeConfig  # noqa: E402

_LAZY = {
    "RopeDynamicsData": "data", "collect_rope_dynamics": "data",
    "NU": "env", "RopeEnv": "env", "make_rope_env": "env", "state_size": "env",
    "DualArmIK": "robot", "IKResult": "robot",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(f"online_gpis.tasks.rope.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["NU", "DualArmIK", "IKResult", "RobotConfig", "RopeConfig", "RopeDynamicsData", "RopeEnv",
           "collect_rope_dynamics", "make_rope_env", "state_size"]
