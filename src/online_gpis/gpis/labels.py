"""Label generation for the GPIS: dynamics-based labels (paper eqs. 2-3) and visual labels.

Dynamics labels. For each state component i of an observed transition ``(X_t, u_t, X_t+1)`` with
nominal prediction ``X^_t+1 = f(X_t, u_t)``::

    Y^i   = min(gamma * d(X_t^i, X_t+1^i) / d(X_t^i, X^_t+1^i), 1)    -> label of X_t+1^i
    Y^^i  = 2 Y^i - 1                                               -> label of X^delta_t+1^i
    X^delta = X_t + delta (X^_t+1 - X_t)

*Zero or tiny predicted displacement.* When ``d(X_t, X^_t+1) <= min_pred_disp`` the nominal model
expected no motion, so the ratio says nothing about obstruction (0/0). Then the visited point is
labelled 1 (it was reached) and *no* predicted point is produced for that component (it would
coincide with X_t and carry no information). ``LabelledPoints.keep_pred`` marks which predicted
points exist.

Visual labels (III.A.2). A component is *visible* iff it projects inside the image in front of the
camera with depth ``z < D(u, v)``, D the depth image captured once without robot and object (the
paper's rule; ``visibility="frame"`` also asks that nothing nearer hides it in the current
frame); visible components get label 1. A component within ``r_c`` of the point cloud P is *in
contact* and gets label 0 (contact takes precedence over visibility); the distance is measured
from the component's position, or from its surface (``contact_offset``: the position's distance
minus the component's radius). The dynamics predictions of visible, non-contact components are
dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from online_gpis.gpis.data import check_point_cloud
from online_gpis.perception import Camera, Frame


@dataclass(frozen=True)
class LabelledPoints:
    """Points and labels produced from one transition.

    Attributes:
        visited: (n, 3) the observed next positions X_t+1.
        visited_labels: (n,) labels Y in [0, 1].
        pred: (n, 3) the interpolated predictions X^delta_t+1.
        pred_labels: (n,) labels 2Y - 1 in [-1, 1].
        keep_pred: (n,) bool, which predicted points are to be added.
    """

    visited: torch.Tensor
    visited_labels: torch.Tensor
    pred: torch.Tensor
    pred_labels: torch.Tensor
    keep_pred: torch.Tensor

    def points_and_labels(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Concatenate the visited points and the kept predicted points: (m, 3), (m,)."""
        pts = torch.cat([self.visited, self.pred[self.keep_pred]])
        lab = torch.cat([self.visited_labels, self.pred_labels[self.keep_pred]])
        return pts, lab


def _check_components(name: str, x: torch.Tensor) -> torch.Tensor:
    x = torch.as_tensor(x, dtype=torch.float64)
    if x.ndim != 2 or x.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {tuple(x.shape)}")
    if not torch.isfinite(x).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    return x


def dynamics_labels(
    x_t: torch.Tensor,
    x_next: torch.Tensor,
    x_pred: torch.Tensor,
    gamma: float = 1.0,
    delta: float = 1.0,
    min_pred_disp: float = 1e-6,
    ratio: str = "distance",
) -> LabelledPoints:
    """Eqs. (2)-(3) per component, with Euclidean d_x.

    Args:
        x_t: (n, 3) component positions at t.
        x_next: (n, 3) observed positions at t + 1.
        x_pred: (n, 3) nominal prediction f(X_t, u_t) at t + 1.
        gamma: >= 1, freespace dynamics-error tolerance.
        delta: in (0, 1], interpolation of the predicted point between X_t and X^_t+1.
        min_pred_disp: predicted displacements at or below this (m) count as zero (see module doc).
        ratio: "distance" (eq. 2: ``|X_t+1 - X_t| / |X^_t+1 - X_t|``) or "projection" (the
            observed progress along the predicted direction, ``(X_t+1 - X_t) . (X^_t+1 - X_t) /
            |X^_t+1 - X_t|^2``, floored at 0): with "distance" a push that slides along a wall
            reads as nearly free (a diagonal push at 45 degrees gives ~0.7), with "projection" as
            half obstructed (~0.5), and a push straight back gives 0 instead of up to 1.
            "split": the visited point keeps eq. 2's distance ratio (it was reached, so it is
            free), and the predicted point's Y is the share of the predicted displacement that the
            prediction error did not cancel, ``1 - |X_t+1 - X^_t+1| / |X^_t+1 - X_t|`` in [0, 1]:
            the same as eq. 2 for free motion (1) and a dead stop (0), and for a slide along a wall
            the share not lost into it (45 degrees: 0.29, so the predicted point, 2.1 cm inside
            the wall at a 3 cm step, reads as interior). With delta < 1 the labelled point lies
            only a fraction delta of the way to X^_t+1, and its Y moves from eq. 2's by that
            fraction: ``(1 - delta) Y + delta Y_kept`` (delta 1: the kept share; delta -> 0: eq. 2).
    """
    if ratio not in ("distance", "projection", "split"):
        raise ValueError(f"ratio must be 'distance', 'projection' or 'split', got {ratio!r}")
    if gamma < 1.0:
        raise ValueError(f"gamma must be >= 1, got {gamma}")
    if not 0.0 < delta <= 1.0:
        raise ValueError(f"delta must be in (0, 1], got {delta}")
    x_t = _check_components("x_t", x_t)
    x_next = _check_components("x_next", x_next)
    x_pred = _check_components("x_pred", x_pred)
    if not (x_t.shape == x_next.shape == x_pred.shape):
        raise ValueError(
            f"shapes differ: x_t {tuple(x_t.shape)}, x_next {tuple(x_next.shape)}, "
            f"x_pred {tuple(x_pred.shape)}"
        )
    d_pred = (x_pred - x_t).norm(dim=-1)
    moving = d_pred > min_pred_disp
    safe = torch.where(moving, d_pred, torch.ones_like(d_pred))
    if ratio in ("distance", "split"):
        r = gamma * (x_next - x_t).norm(dim=-1) / safe
    else:
        r = gamma * ((x_next - x_t) * (x_pred - x_t)).sum(-1).clamp_min(0.0) / safe**2
    y = torch.where(moving, r.clamp(max=1.0), torch.ones_like(r))
    y_pred = y
    if ratio == "split":
        kept = (1.0 - (x_next - x_pred).norm(dim=-1) / safe).clamp(0.0, 1.0)
        y_kept = torch.where(moving, (gamma * kept).clamp(max=1.0), torch.ones_like(kept))
        y_pred = (1.0 - delta) * y + delta * y_kept  # delta 1: exactly the kept share
    pred = x_t + delta * (x_pred - x_t)
    return LabelledPoints(x_next, y, pred, 2.0 * y_pred - 1.0, moving)


# ----------------------------------------------------------------------------- visual labels
# the camera and its frames are :mod:`online_gpis.perception`'s


@dataclass(frozen=True)
class VisualLabels:
    """Per component: visible (n,) bool and in contact (n,) bool."""

    visible: np.ndarray
    contact: np.ndarray


class VisualLabeller:
    """Visibility by depth test and contact by distance to the point cloud.

    Args:
        camera: the fixed camera.
        depth: (H, W) depth image D (metres along the optical axis); non-finite or <= 0 pixels
            mean "nothing seen" (infinitely far).
        cloud: (P, 3) world point cloud of the scene, P >= 1.
        r_c: contact radius (m).
        visibility: ``"scene"`` (the paper's: ``z < D(u, v)``) or ``"frame"`` (also ``z <=
            frame.depth(u, v) + tol_m`` in the current frame, when one is given).
        contact_offset: subtracted from each component's distance to P before the ``r_c`` test
            (m; the component's radius measures contact from its surface; 0: from its position).
    """

    def __init__(self, camera: Camera, depth: np.ndarray, cloud: np.ndarray, r_c: float,
                 visibility: str = "scene", contact_offset: float = 0.0) -> None:
        from scipy.spatial import cKDTree

        depth = np.asarray(depth, dtype=np.float64)
        if depth.shape != (camera.height, camera.width):
            raise ValueError(
                f"depth image shape {depth.shape} does not match the camera "
                f"({camera.height}, {camera.width})"
            )
        cloud = check_point_cloud(cloud)
        if not r_c > 0:
            raise ValueError(f"contact radius r_c must be > 0, got {r_c}")
        if visibility not in ("scene", "frame"):
            raise ValueError(f"visibility must be 'scene' or 'frame', got {visibility!r}")
        if not (np.isfinite(contact_offset) and contact_offset >= 0):
            raise ValueError(f"contact_offset must be finite and >= 0, got {contact_offset}")
        self.camera = camera
        self.depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.inf)
        self.tree = cKDTree(cloud)
        self.r_c = float(r_c)
        self.visibility = visibility
        self.contact_offset = float(contact_offset)

    def __call__(self, points: np.ndarray, frame: Frame | None = None, tol_m: float = 0.02) -> VisualLabels:
        """Label component positions (n, 3).

        Args:
            points: (n, 3) component positions (the state estimate).
            frame: the current frame, read only with ``visibility="frame"``: a component in front
                of D then counts as visible only if nothing nearer the camera hides it now (the
                robot, another part of the object): ``z <= frame.depth(u, v) + tol_m``.
            tol_m: depth tolerance (m) for that test (the object's own surface lies ~1 radius
                in front of its centre line).
        """
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points must have shape (n, 3), got {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError("points contain NaN or infinite values")
        u, v, z = self.camera.project(p)
        cam = self.camera
        inside = (z > 0) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        visible = np.zeros(len(p), dtype=bool)
        if inside.any():
            ui = np.floor(u[inside]).astype(np.int64)
            vi = np.floor(v[inside]).astype(np.int64)
            visible[inside] = z[inside] < self.depth[vi, ui]
            if frame is not None and self.visibility == "frame":
                if frame.depth.shape != self.depth.shape:
                    raise ValueError(f"frame depth {frame.depth.shape} differs from D {self.depth.shape}")
                now = np.where(np.isfinite(frame.depth) & (frame.depth > 0), frame.depth, np.inf)
                visible[inside] &= z[inside] <= now[vi, ui] + tol_m
        dist, _ = self.tree.query(p, k=1)
        contact = dist - self.contact_offset <= self.r_c
        return VisualLabels(visible=visible, contact=contact)


def clean_labels(labels: LabelledPoints, visual: VisualLabels) -> LabelledPoints:
    """Apply visual labels to dynamics labels (paper III.A.2).

    Contact components: visited label 0. Visible, non-contact components: visited label 1 and
    their predicted point dropped. Others keep their dynamics labels.
    """
    contact = torch.as_tensor(visual.contact, device=labels.visited.device)
    visible = torch.as_tensor(visual.visible, device=labels.visited.device) & ~contact
    if contact.shape != labels.visited_labels.shape or visible.shape != contact.shape:
        raise ValueError(
            f"visual labels for {tuple(contact.shape)} components, dynamics labels for "
            f"{tuple(labels.visited_labels.shape)}"
        )
    y = labels.visited_labels.clone()
    y[visible] = 1.0
    y[contact] = 0.0
    keep = labels.keep_pred & ~visible
    return LabelledPoints(labels.visited, y, labels.pred, labels.pred_labels, keep)
