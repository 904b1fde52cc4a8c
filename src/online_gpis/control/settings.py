"""What a controller factory reads: the run's settings and the bound task, as typing protocols.

A method's factory is called as ``factory(cfg, binding)`` (``online_gpis.methods``). The run
configuration (:class:`~online_gpis.experiments.run.RunConfig`) and the task binding
(:class:`~online_gpis.tasks.base.TaskBinding`) live above the controllers, so the factories type
against these protocols instead: any object with these attributes will do (a test's namespace,
another project's run config). Read-only properties, since the configs are frozen.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np
import torch

from online_gpis.control.costs import CostConfig
from online_gpis.control.mppi import MPPIConfig
from online_gpis.gpis.config import GPISConfig

if TYPE_CHECKING:
    from online_gpis.perception import Camera


class ControlSettings(Protocol):
    """The run settings every controller factory may read."""

    @property
    def task(self) -> str: ...

    @property
    def seed(self) -> int: ...

    @property
    def device(self) -> str: ...

    @property
    def gpis(self) -> GPISConfig: ...

    @property
    def mppi(self) -> MPPIConfig: ...

    @property
    def cost(self) -> CostConfig: ...


class ControlBinding(Protocol):
    """What a controller factory reads of a bound task (the fields of ``TaskBinding``)."""

    #: nominal f: (B, nx), (B, nu) -> (B, nx), batched
    dynamics: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    #: (..., nx) -> (..., n, 3), the state's components in R^3
    components: Callable[[torch.Tensor], torch.Tensor]
    #: (g,) the components that have goals
    goal_idx: torch.Tensor
    nx: int
    nu: int
    camera: Camera | None
    scene_depth: np.ndarray | None
    scene_cloud: np.ndarray | None
    voxel_bounds: tuple[tuple[float, float, float], tuple[float, float, float]] | None
    #: (nx,) the nominal model's one-step error as the controller sees the state, or None
    error_scale: torch.Tensor | None

    def goals(self) -> torch.Tensor:
        """(g, 3) the goal positions (read after the env's reset)."""
        ...


__all__ = ["ControlBinding", "ControlSettings"]
