"""The rope's tracked state estimate: CDCPD2 on the camera frame, in the estimator slot.

State (81,): the 25 tracked link centres (75) then the two tool positions (6). The tool
positions come from the robot's proprioception (``sensors.reading("tools")``: the robot knows
where its tools are); the links come from :class:`~online_gpis.tracking.cdcpd.CDCPDTracker` on
the frame's rope points. As in the paper (which tracks from a known initial state),
:meth:`CDCPDEstimator.reset` starts the tracker from the link centres of the initial state
``x0``; afterwards only the sensors are read.

Rope model: a straight template of ``n_links`` nodes ``link_length_m`` apart. The end links are
welded to the tools, their centres half a link away: by default (``pins="offset"``) the pins are
``|y_0 - (tool_left + o_left)| <= 5 mm`` (and likewise for node 24), with the offsets o measured
at reset and held in the world frame; ``pins="ball"`` uses ``|y_0 - tool_left| <= l / 2`` only.
The camera sees the rope's surface: points are pushed back along their camera rays by
``surface_offset_ratio`` times the radius before tracking. The hook is not given to the tracker
(the robot does not know the obstacles); ``obstacles="hook"`` gives it the hook's boxes (an
oracle, for comparison).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal, Protocol

import numpy as np

from online_gpis.config import check
from online_gpis.perception import Sensors
from online_gpis.tracking.base import StateEstimator
from online_gpis.tracking.cdcpd import (
    CDCPDConfig,
    CDCPDTracker,
    diminishing_rigidity_prediction,
    straight_template,
)


@dataclass(frozen=True)
class RopeTrackingConfig:
    """The rope estimator's options around the tracker.

    Attributes:
        tracker: the CDCPD parameters; its ``pin_radius_m`` is replaced by :attr:`pin_radius_m`.
        pins: ``"offset"``: the end link centres are pinned at the tools plus their offsets
            at reset (held in the world frame: the tools keep their orientation up to the IK's
            orientation error), within ``pin_radius_m`` (``None``: 0.5 cm); ``"ball"``: within
            ``pin_radius_m`` of the tools (``None``: half a link, where the weld holds them).
        pin_radius_m: see ``pins`` (m).
        obstacles: ``"none"`` (default: the obstacles are unknown) or ``"hook"`` (the hook's
            boxes from the env config, an oracle).
        prediction: Y_pred of CDCPD2's prediction term (weight ``tracker.zeta``):
            ``"rigidity"`` (default) moves the last estimate with the tools' measured motion by
            diminishing rigidity (:func:`~online_gpis.tracking.cdcpd.diminishing_rigidity_prediction`;
            the constraint-Jacobian model would need the obstacles, which the robot does not
            know); ``"previous"``: Y_pred = the last estimate (the lab's "no prediction");
            ``"none"``: no prediction term (CDCPD without the 2).
        rigidity_k_per_m: the diminishing rigidity's decay rate along the rope (1 / m); 4 is
            where its one-step error on the rope's free-space motion is smallest (8.9 mm).
    """

    tracker: CDCPDConfig = field(default_factory=CDCPDConfig)
    pins: Literal["offset", "ball"] = "offset"
    pin_radius_m: float | None = None
    obstacles: Literal["none", "hook"] = "none"
    prediction: Literal["rigidity", "previous", "none"] = "rigidity"
    rigidity_k_per_m: float = 4.0

    def __post_init__(self) -> None:
        check(self.pin_radius_m is None or (math.isfinite(self.pin_radius_m) and self.pin_radius_m >= 0),
              f"pin_radius_m must be None or >= 0, got {self.pin_radius_m}")
        check(self.pins in ("offset", "ball"), f"pins must be 'offset' or 'ball', got {self.pins!r}")
        check(self.obstacles in ("none", "hook"),
              f"obstacles must be 'none' or 'hook', got {self.obstacles!r}")
        check(self.prediction in ("rigidity", "previous", "none"),
              f"prediction must be 'rigidity', 'previous' or 'none', got {self.prediction!r}")
        check(math.isfinite(self.rigidity_k_per_m) and self.rigidity_k_per_m >= 0,
              f"rigidity_k_per_m must be >= 0, got {self.rigidity_k_per_m}")


class CDCPDEstimator(StateEstimator):
    """CDCPD2 rope tracking as a :class:`StateEstimator`.

    Args:
        n_links, link_length_m, rope_radius_m: the rope model.
        cfg: :class:`RopeTrackingConfig`.
        hook_boxes: ``(centres (B, 3), halves (B, 3))`` for ``obstacles="hook"``.

    ``diagnostics`` after each update: ``event`` (a :data:`~online_gpis.tracking.cdcpd.EVENTS`
    name), the counters ``n_empty``, ``n_nan``, ``n_fail`` (failed or not converged) and
    ``n_fallback`` (QP fell back to the projection) since reset, and the frame's
    ``iterations``, ``sigma2``, ``n_points``, ``time_s``, ``cpd_s``, ``constraint_s``,
    ``max_edge_ratio`` (longest edge / template edge).
    """

    name = "cdcpd"

    def __init__(self, n_links: int, link_length_m: float, rope_radius_m: float,
                 cfg: RopeTrackingConfig | None = None,
                 hook_boxes: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        super().__init__()
        self.cfg = cfg = RopeTrackingConfig() if cfg is None else cfg
        self.n_links = int(n_links)
        if cfg.pin_radius_m is not None:
            pin = cfg.pin_radius_m
        else:
            pin = 0.005 if cfg.pins == "offset" else link_length_m / 2
        tcfg = replace(cfg.tracker, pin_radius_m=pin)
        obstacles = hook_boxes if cfg.obstacles == "hook" else None
        if cfg.obstacles == "hook" and hook_boxes is None:
            raise ValueError("obstacles='hook' needs hook_boxes")
        self.tracker = CDCPDTracker(straight_template(self.n_links, link_length_m), tcfg,
                                    rope_radius_m=rope_radius_m, pinned=(0, -1), obstacles=obstacles)
        self._counts = {"n_empty": 0, "n_nan": 0, "n_fail": 0, "n_fallback": 0}
        self._pin_offset = np.zeros((2, 3))  # end link centre - tool, from reset (pins="offset")
        self._grippers: np.ndarray | None = None  # the tools at the last frame (the prediction)

    def _state(self, nodes: np.ndarray, grippers: np.ndarray) -> np.ndarray:
        return np.concatenate([nodes.ravel(), grippers.ravel()])  # (3 n + 6,)

    def reset(self, x0: np.ndarray, sensors: Sensors) -> np.ndarray:
        x0 = np.asarray(x0, dtype=np.float64).reshape(-1)
        n = self.n_links
        if x0.shape != (3 * n + 6,):
            raise ValueError(f"x0 must have shape ({3 * n + 6},), got {x0.shape}")
        nodes = x0[: 3 * n].reshape(n, 3)
        self.tracker.reset(nodes)  # the known initial state
        grippers = self._tools(sensors)
        if self.cfg.pins == "offset":
            self._pin_offset = nodes[[0, -1]] - grippers
        self._counts = dict.fromkeys(self._counts, 0)
        self._grippers = grippers.copy()
        self.diagnostics = {"event": "reset", **self._counts}
        return self._state(self.tracker.nodes, grippers)

    @staticmethod
    def _tools(sensors: Sensors) -> np.ndarray:
        """The tools' positions (2, 3) from the robot's proprioception (``"tools"``)."""
        tools = np.array(sensors.reading("tools"), dtype=np.float64)
        if tools.shape != (2, 3):
            raise ValueError(f"proprioception 'tools' must have shape (2, 3), got {tools.shape}")
        return tools

    def predict(self, grippers: np.ndarray) -> np.ndarray | None:
        """Y_pred (n, 3) for the tools now at ``grippers`` (2, 3), from the last estimate and the
        tools' motion since the last frame (``cfg.prediction``); ``None`` for ``"none"``."""
        y = self.tracker.nodes
        if self.cfg.prediction == "none" or y is None:
            return None
        if self.cfg.prediction == "previous" or self._grippers is None:
            return y.copy()
        return diminishing_rigidity_prediction(y, self.tracker.template, self.tracker.pinned,
                                               grippers - self._grippers, self.cfg.rigidity_k_per_m)

    def update(self, sensors: Sensors, truth: np.ndarray | None = None) -> np.ndarray:
        grippers = self._tools(sensors)
        frame = sensors.frame
        if frame is None:
            points, origin = np.zeros((0, 3)), None
        else:
            points, origin = frame.object_points(), frame.camera.origin
        y_pred = self.predict(grippers)
        self._grippers = grippers.copy()
        res = self.tracker.step(points, grippers + self._pin_offset, origin, frame=frame, y_pred=y_pred)
        key = {"empty": "n_empty", "nan": "n_nan", "fail": "n_fail", "not_converged": "n_fail"}
        if res.event in key:
            self._counts[key[res.event]] += 1
        self._counts["n_fallback"] += int(res.constraint_fallback)
        edges = np.linalg.norm(np.diff(res.nodes, axis=0), axis=1)
        template_edge = self.tracker.edge_max / (1 + self.tracker.cfg.edge_slack)
        self.diagnostics = {
            "event": res.event, **self._counts, "iterations": res.iterations, "sigma2": res.sigma2,
            "n_points": res.n_points, "time_s": res.time_s, "cpd_s": res.cpd_s,
            "constraint_s": res.constraint_s, "max_edge_ratio": float((edges / template_edge).max()),
        }
        return self._state(res.nodes, grippers)


class RopeModel(Protocol):
    """What the tracker is told of the rope (the task's ``object_model``: ``RopeConfig``)."""

    n_links: int
    link_length_m: float
    rope_radius_m: float

    def hook_boxes(self) -> list[tuple[str, Sequence[float], Sequence[float]]]:
        """(name, centre (3,), half sizes (3,)) of the hook's boxes (``obstacles="hook"`` only)."""
        ...


class TrackingSettings(Protocol):
    """The run settings the tracker's factory reads."""

    @property
    def cdcpd(self) -> RopeTrackingConfig: ...


class TrackedTask(Protocol):
    """What the tracker's factory reads of the bound task: the manipulated object's model."""

    @property
    def object_model(self) -> RopeModel | None: ...


def make_cdcpd_estimator(cfg: TrackingSettings, binding: TrackedTask) -> CDCPDEstimator:
    """The estimator registry's factory: the rope model from the task's ``object_model`` and the
    tracker's settings from the run config's ``cdcpd`` section (a :class:`RopeTrackingConfig`)."""
    rc = binding.object_model
    if rc is None:
        raise ValueError("the rope tracker needs the task's object model (TaskBinding.object_model)")
    tcfg = cfg.cdcpd
    if not isinstance(tcfg, RopeTrackingConfig):
        raise TypeError(f"cfg.cdcpd must be a RopeTrackingConfig, got {type(tcfg).__name__}")
    boxes = None
    if tcfg.obstacles == "hook":
        hook = rc.hook_boxes()
        boxes = (np.array([b[1] for b in hook]), np.array([b[2] for b in hook]))
    return CDCPDEstimator(rc.n_links, rc.link_length_m, rc.rope_radius_m, tcfg, boxes)


__all__ = ["CDCPDEstimator", "RopeTrackingConfig", "make_cdcpd_estimator"]
