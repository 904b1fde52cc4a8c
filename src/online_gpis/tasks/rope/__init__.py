"""The rope task (paper IV.B) in MuJoCo: a two-armed robot lifts a rope out from under a hook.

Importing this package imports MuJoCo. Offscreen rendering uses ``MUJOCO_GL`` (set to ``egl``
here unless already set, which must happen before MuJoCo is first imported).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from online_gpis.tasks.rope.config import RobotConfig, RopeConfig  # noqa: E402
from online_gpis.tasks.rope.data import RopeDynamicsData, collect_rope_dynamics  # noqa: E402
from online_gpis.tasks.rope.env import NU, RopeEnv, RopeFrame, make_rope_env, state_size  # noqa: E402
from online_gpis.tasks.rope.robot import DualArmIK, IKResult  # noqa: E402

__all__ = ["NU", "DualArmIK", "IKResult", "RobotConfig", "RopeConfig", "RopeDynamicsData", "RopeEnv",
           "RopeFrame", "collect_rope_dynamics", "make_rope_env", "state_size"]
