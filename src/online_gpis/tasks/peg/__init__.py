"""Peg-in-hole tasks (Peg-U, Peg-I, Peg-T, generated boards, empty board) in PyBullet.

Importing this package imports PyBullet; use :func:`online_gpis.tasks.base.make_task` for lazy
construction.
"""

from online_gpis.tasks.peg.config import PegConfig
from online_gpis.tasks.peg.env import NU, NX, PegEnv, make_peg_env
from online_gpis.tasks.peg.layout import Box, Layout, known_layouts, load_layout
from online_gpis.tasks.peg.random_layout import generate, random_layout

__all__ = ["NU", "NX", "Box", "Layout", "PegConfig", "PegEnv", "generate", "known_layouts",
           "load_layout", "make_peg_env", "random_layout"]
