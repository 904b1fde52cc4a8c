"""What a task's room returns: its binding to the controller and an episode's record.

The rooms and their registry are in :mod:`online_gpis.tasks.registry`; a room's ``bind`` returns
a :class:`TaskBinding`, and its ``plot_episode`` draws an :class:`EpisodeRecord`. What each method
runs with on a task (its settings) is :mod:`online_gpis.settings`'s. This module imports no room,
no controller and no simulator.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch

from online_gpis.perception import Sensors

if TYPE_CHECKING:
    from online_gpis.perception import Camera, Frame


class _Dtype(Protocol):
    @property
    def torch_dtype(self) -> torch.dtype: ...


class _Uncertainty(Protocol):
    @property
    def use_uncertainty(self) -> bool: ...


class _ToolError(Protocol):
    @property
    def default_error_scale(self) -> float: ...


class TaskSettings(Protocol):
    """What a room reads of the run configuration (``RunConfig`` has it all; the room is below
    the experiments, so it types against this): the run's identity, its step budget and env
    options, and three method settings that shape the binding or the figures: the dtype the
    controller plans in (the dynamics are built in it), whether the figures draw ``mu + Z sigma``
    or the mean, and TAMPC's error scale for the entries the model has no statistic for."""

    @property
    def task(self) -> str: ...

    @property
    def method(self) -> str: ...

    @property
    def seed(self) -> int: ...

    @property
    def max_steps(self) -> int: ...

    @property
    def layout(self) -> str | None: ...

    @property
    def env(self) -> Mapping[str, Any]: ...

    @property
    def estimator(self) -> str: ...

    @property
    def device(self) -> str: ...

    @property
    def mppi(self) -> _Dtype: ...

    @property
    def cost(self) -> _Uncertainty: ...

    @property
    def tampc(self) -> _ToolError: ...


@dataclass
class TaskBinding:
    """What a controller and the loop need from a bound task.

    Attributes:
        env: the Gymnasium env (``reset`` / ``step``; ``env.goal`` holds the goal positions).
        dynamics: nominal f: (B, nx), (B, nu) -> (B, nx), batched.
        components: (..., nx) -> (..., n, 3), the state's components in R^3 (the GPIS's points).
        goal_idx: (g,) the components that have goals (``env.goal`` is (g, 3) or (3,)).
        nx, nu: state and control sizes.
        camera: the fixed camera, or ``None`` for a task without vision.
        scene_depth: (H, W) the environment's depth image D (no robot, no object), with camera.
        scene_cloud: (P, 3) the environment's point cloud P, with camera.
        render: ``render(env) -> Frame`` of the current scene, with camera (``None``: the
            step's frame was lost, a perturbation of the camera).
        object_model: what the robot is told of the manipulated object, for its state
            estimators (the rope: its ``RopeConfig``: links, link length, radius); ``None``.
        proprioception: ``proprioception(env, info) -> {name: array}``, what the robot reads of
            itself after a step (the rope: ``"tools"`` (2, 3)), the state estimators' channel
            besides the frame (:class:`~online_gpis.perception.Sensors`); ``None``: nothing.
        voxel_bounds: ((3,), (3,)) corners of the voxel prior's grid (default: P's bounding box).
        snapshot: ``snapshot(env) -> (H, W, 3) uint8``, one video image of the current scene.
        error_scale: (nx,) the nominal dynamics' mean absolute one-step error per state entry as
            the controller sees the state (through the run's estimator); ``None``: the model's
            own (its ``mean_abs_error``). TAMPC's prediction-error test divides by it.
        applied_action: ``applied_action(info) -> (nu,)``, the control the robot executed in a
            step as it knows it (the rope: the tool displacement its joint targets command after
            the workspace and IK limits), for ``RunConfig.observe_action="applied"``; ``None``:
            the task executes its commands as given (or cannot say).
    """

    env: Any
    dynamics: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    components: Callable[[torch.Tensor], torch.Tensor]
    goal_idx: torch.Tensor
    nx: int
    nu: int
    camera: Camera | None = None
    scene_depth: np.ndarray | None = None
    scene_cloud: np.ndarray | None = None
    render: Callable[[Any], Frame | None] | None = None
    proprioception: Callable[[Any, dict[str, Any]], dict[str, np.ndarray]] | None = None
    object_model: Any = None
    voxel_bounds: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    snapshot: Callable[[Any], np.ndarray] | None = None
    error_scale: torch.Tensor | None = None
    applied_action: Callable[[dict[str, Any]], np.ndarray] | None = None

    def sense(self, info: dict[str, Any]) -> Sensors:
        """What the robot senses now: the camera frame (``render``) and its proprioception."""
        frame = self.render(self.env) if self.render is not None else None
        own = self.proprioception(self.env, info) if self.proprioception is not None else {}
        return Sensors(frame, own)

    def goals(self) -> torch.Tensor:
        """The env's goal positions as (g, 3) float64 (read after ``reset``)."""
        g = torch.as_tensor(np.asarray(self.env.goal, dtype=np.float64)).reshape(-1, 3)
        if g.shape[0] != self.goal_idx.shape[0]:
            raise ValueError(f"{g.shape[0]} goals for {self.goal_idx.shape[0]} goal components")
        return g


@dataclass
class EpisodeRecord:
    """One finished episode, as the task's figures need it.

    Attributes:
        cfg: the run config (``task``, ``method``, ``seed``, ``cost``...).
        binding: the task binding (its env is still open when figures are drawn live; closed or
            rebuilt when redrawn from a folder).
        states: (T + 1, nx) true states; estimates: (T + 1, nx) the controller's estimates.
        goals: (g, 3).
        gpis: the final GPIS, or ``None``.
        success, steps: the outcome.
    """

    cfg: TaskSettings
    binding: TaskBinding
    states: np.ndarray
    estimates: np.ndarray
    goals: np.ndarray
    gpis: Any | None
    success: bool
    steps: int

    @property
    def title(self) -> str:
        outcome = "success" if self.success else "failure"
        return f"{self.cfg.task} / {self.cfg.method} / seed {self.cfg.seed}: {outcome} in {self.steps} steps"
