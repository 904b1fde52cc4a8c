"""The controller contract shared by the GPIS-MPPI method and the baselines.

The experiment loop drives any controller the same way::

    ctrl.reset(x0)
    u = ctrl.command(x0)
    for t in range(budget):
        x_next = env.step(u)
        ctrl.observe(x, u, x_next, frame)  # learn from the transition (labels, GPIS update, modes)
        u = ctrl.command(x_next)       # plan from the new state, one MPPI step executed
        x = x_next

``frame`` is the task's camera frame of the new state (``online_gpis.perception.Frame``), or
``None`` for a task without a camera. States are 1-d tensors of size ``nx`` and controls of size
``nu`` (float, any device the controller was built on). ``diagnostics`` holds plain floats about
the last call (cost terms, timings, mode), which the loop writes to the per-step records.
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING, Any

import torch

if TYPE_CHECKING:
    from online_gpis.perception import Frame


class Controller(abc.ABC):
    """Base class of every controller: reset / observe / command, plus per-step diagnostics."""

    #: state and control sizes
    nx: int
    nu: int

    def __init__(self) -> None:
        self.diagnostics: dict[str, Any] = {}

    @abc.abstractmethod
    def reset(self, state: torch.Tensor) -> None:
        """Start a new episode from ``state`` (nx,)."""

    @abc.abstractmethod
    def observe(
        self, state: torch.Tensor, action: torch.Tensor, next_state: torch.Tensor, frame: Frame | None = None
    ) -> None:
        """Learn from the executed transition ``(state (nx,), action (nu,), next_state (nx,))``;
        ``frame`` is the camera frame of ``next_state`` where the task has a camera."""

    @abc.abstractmethod
    def command(self, state: torch.Tensor) -> torch.Tensor:
        """Return the control (nu,) to execute from ``state`` (nx,)."""

    @staticmethod
    def check_state(state: torch.Tensor, nx: int, name: str = "state") -> torch.Tensor:
        """Validate a state vector: shape (nx,) and finite; raises ValueError naming the problem."""
        if not torch.is_tensor(state):
            state = torch.as_tensor(state)
        if state.shape != (nx,):
            raise ValueError(f"{name} must have shape ({nx},), got {tuple(state.shape)}")
        if not torch.isfinite(state).all():
            raise ValueError(f"{name} contains NaN or infinite values: {state.tolist()}")
        return state
