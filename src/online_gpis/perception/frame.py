"""One camera frame (depth, the manipulated object's mask, its camera) and what the robot senses
after a step (:class:`Sensors`: the frame and the robot's own readings)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from online_gpis.perception.camera import Camera


@dataclass(frozen=True)
class Frame:
    """One camera frame of the current scene (robot and manipulated object included).

    Attributes:
        depth: (H, W) depth along the optical axis (m); non-finite or <= 0: nothing seen.
        mask: (H, W) bool, the manipulated object's pixels (segmentation).
        camera: the camera that took it.
    """

    depth: np.ndarray
    mask: np.ndarray
    camera: Camera

    def __post_init__(self) -> None:
        d = np.asarray(self.depth, dtype=np.float64)
        m = np.asarray(self.mask, dtype=bool)
        shape = (self.camera.height, self.camera.width)
        if d.shape != shape or m.shape != shape:
            raise ValueError(
                f"frame depth {d.shape} and mask {m.shape} must match the camera's (H, W) = {shape}"
            )
        object.__setattr__(self, "depth", d)
        object.__setattr__(self, "mask", m)

    def object_points(self) -> np.ndarray:
        """The object's pixels back-projected to world points (P, 3) (valid depth only)."""
        return self.camera.back_project(self.depth, self.mask)


@dataclass(frozen=True)
class Sensors:
    """What the robot senses after a step: the channel a state estimator reads.

    Attributes:
        frame: the camera's frame of the scene, or ``None`` (a task without a camera, or a lost
            frame).
        proprioception: the robot's readings of itself, as the task declares them (name ->
            array; the rope: ``"tools"`` (2, 3), its tool centre points, which a robot knows from
            its joint encoders and kinematics). Never the manipulated object's state.
    """

    frame: Frame | None = None
    proprioception: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.frame is not None and not isinstance(self.frame, Frame):
            raise TypeError(f"Sensors.frame must be a Frame or None, got {type(self.frame).__name__}")
        readings = {}
        for k, v in dict(self.proprioception).items():
            a = np.array(v, dtype=np.float64)
            if not np.isfinite(a).all():
                raise ValueError(f"proprioception {k!r} contains NaN or infinite values")
            a.setflags(write=False)
            readings[str(k)] = a
        object.__setattr__(self, "proprioception", MappingProxyType(readings))

    def reading(self, name: str) -> np.ndarray:
        """The proprioceptive reading ``name``; a clear error where the task declares none."""
        try:
            return self.proprioception[name]
        except KeyError:
            raise KeyError(
                f"no proprioceptive reading {name!r}; this task declares {sorted(self.proprioception)}"
            ) from None
