"""The rope's tracked state estimate: CDCPD2 on the camera frame, in the estimator slot.

State (81,): the 25 tracked link centres (75) then the two tool positions (6). The tool
positions come from ``info["grippers"]`` (the robot knows where its tools are); the links come
from :class:`~online_gpis.tracking.cdcpd.CDCPDTracker` on the frame's rope points. As in the
paper (which tracks from a known initial state), :meth:`CDCPDEstimator.reset` starts the tracker
from the true link centres in ``obs``; afterwards ``obs`` is never read.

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
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from online_gpis.config import check
from online_gpis.tracking.base import StateEstimator
from online_gpis.tracking.cdcpd import CDCPDConfig, CDCPDTracker, straight_template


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
    """

    tracker: CDCPDConfig = field(default_factory=CDCPDConfig)
    pins: Literal["offset", "ball"] = "offset"
    pin_radius_m: float | None = None
    obstacles: Literal["none", "hook"] = "none"

    def __post_init__(self) -> None:
        check(self.pin_radius_m is None or (math.isfinite(self.pin_radius_m) and self.pin_radius_m >= 0),
              f"pin_radius_m must be None or >= 0, got {self.pin_radius_m}")
        check(self.pins in ("offset", "ball"), f"pins must be 'offset' or 'ball', got {self.pins!r}")
        check(self.obstacles in ("none", "hook"),
              f"obstacles must be 'none' or 'hook', got {self.obstacles!r}")


def camera_origin(extrinsics: np.ndarray) -> np.ndarray:
    """The camera centre (3,) in the world from a world-to-camera transform (4, 4)."""
    e = np.asarray(extrinsics, dtype=np.float64)
    return -e[:3, :3].T @ e[:3, 3]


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

    def _state(self, nodes: np.ndarray, grippers: np.ndarray) -> np.ndarray:
        return np.concatenate([nodes.ravel(), grippers.ravel()])  # (3 n + 6,)

    def reset(self, obs: np.ndarray, frame: Any | None, info: dict[str, Any]) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64).reshape(-1)
        n = self.n_links
        if obs.shape != (3 * n + 6,):
            raise ValueError(f"obs must have shape ({3 * n + 6},), got {obs.shape}")
        nodes = obs[: 3 * n].reshape(n, 3)
        self.tracker.reset(nodes)  # the known initial state
        grippers = np.asarray(info["grippers"], dtype=np.float64).reshape(2, 3)
        if self.cfg.pins == "offset":
            self._pin_offset = nodes[[0, -1]] - grippers
        self._counts = dict.fromkeys(self._counts, 0)
        self.diagnostics = {"event": "reset", **self._counts}
        return self._state(self.tracker.nodes, grippers)

    def update(self, obs: np.ndarray, frame: Any | None, info: dict[str, Any]) -> np.ndarray:
        grippers = np.asarray(info["grippers"], dtype=np.float64).reshape(2, 3)
        if frame is None:
            points, origin = np.zeros((0, 3)), None
        else:
            points, origin = frame.object_points(), camera_origin(frame.camera.extrinsics)
        res = self.tracker.step(points, grippers + self._pin_offset, origin)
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


def make_cdcpd_estimator(cfg: Any, binding: Any) -> CDCPDEstimator:
    """The estimator registry's factory: the rope model from the bound env's config.

    The tracker parameters are :class:`RopeTrackingConfig`'s defaults, or ``cfg.cdcpd`` when the
    run config carries one (a :class:`RopeTrackingConfig` or a mapping of its fields).
    """
    rc = binding.env.config
    tcfg = getattr(cfg, "cdcpd", None)
    if isinstance(tcfg, dict):
        from online_gpis.config import from_dict

        tcfg = from_dict(RopeTrackingConfig, tcfg)
    if tcfg is None:
        tcfg = RopeTrackingConfig()
    boxes = None
    if tcfg.obstacles == "hook":
        boxes = (np.array([rc.pole_pos, rc.arm_pos, rc.tip_pos]),
                 np.array([rc.pole_half, rc.arm_half, rc.tip_half]))
    return CDCPDEstimator(rc.n_links, rc.link_length_m, rc.rope_radius_m, tcfg, boxes)


__all__ = ["CDCPDEstimator", "RopeTrackingConfig", "camera_origin", "make_cdcpd_estimator"]
