"""The state-estimator slot: what the controller believes the state is, from what the robot senses.

The loop calls, per episode and step::

    x_est = estimator.reset(x0, sensors)                # x0: the known initial state (nx,)
    x_est = estimator.update(sensors)                   # after every step
    x_est = estimator.update(sensors, truth=obs)        # only if estimator.reads_true_state

``sensors`` is a :class:`~online_gpis.perception.Sensors`: the camera frame of the new state (or
``None``) and the robot's proprioception as the task declares it (the rope: its tool centre
points). That is the whole channel: a tracker never reads the simulator's state after the
start, nor the env's internals. The ground-truth mode (:class:`TrueState`) declares
``reads_true_state`` and is handed the simulator's state instead. The run folder logs both the
true and the estimated state.
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar

import numpy as np

from online_gpis.perception import Sensors


class StateEstimator(abc.ABC):
    """Base class: ``reset`` at the start of an episode, ``update`` after every step."""

    #: name in :data:`online_gpis.tracking.registry.ESTIMATORS`
    name: str = ""
    #: whether ``update`` is handed the simulator's true state (the ground-truth mode only)
    reads_true_state: ClassVar[bool] = False

    def __init__(self) -> None:
        #: plain values about the last update (logged per step), e.g. a tracker's iterations
        self.diagnostics: dict[str, Any] = {}

    @abc.abstractmethod
    def reset(self, x0: np.ndarray, sensors: Sensors) -> np.ndarray:
        """Start an episode from its known initial state ``x0`` (nx,) and the first sensing;
        returns the first estimate (nx,)."""

    @abc.abstractmethod
    def update(self, sensors: Sensors, truth: np.ndarray | None = None) -> np.ndarray:
        """The estimate (nx,) after a step, from ``sensors``; ``truth`` (nx,) is the simulator's
        state, given only to an estimator that declares :attr:`reads_true_state`."""


class TrueState(StateEstimator):
    """The simulator's state, unchanged (the ground-truth mode)."""

    name = "true"
    reads_true_state = True

    def reset(self, x0: np.ndarray, sensors: Sensors) -> np.ndarray:
        return np.asarray(x0, dtype=np.float64).copy()

    def update(self, sensors: Sensors, truth: np.ndarray | None = None) -> np.ndarray:
        if truth is None:
            raise ValueError("the true-state estimator needs the simulator's state (truth=...)")
        return np.asarray(truth, dtype=np.float64).copy()


#: name -> "module:factory"; a factory is called as ``factory(cfg, binding) -> StateEstimator``
def make_true_state(cfg: object, binding: object) -> TrueState:
    return TrueState()
