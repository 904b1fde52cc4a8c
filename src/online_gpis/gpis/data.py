"""The GPIS's online data set: labelled points in R^3 with a capacity D_max.

The paper (III.A.4) bounds the data set at ``D_max`` and removes "data whose label values are
closest to the mean label value of the data set to preserve diversity". Here that rule is made
deterministic:

1. new points are appended after the whole batch is validated (shapes, finite values, points
   within :data:`POINT_LIMIT_M`, labels within :data:`LABEL_LIMIT`), so a bad batch leaves the
   data unchanged;
2. if the size exceeds ``capacity``, the mean label ``ybar`` of the *whole* set (old + new) is
   computed once, and the ``size - capacity`` unpinned points with the smallest ``|y - ybar|``
   are removed, ties broken by age (the older point goes first);
3. pinned points (goal seeds, by default) are never removed.
"""

from __future__ import annotations

import numbers

import numpy as np
import torch

#: the largest |coordinate| (m) a data point may have. The GPIS's points are positions in the
#: robot's workspace frame; the kernel is evaluated in matmul form on coordinates centred on the
#: data's mean, whose rounding grows with the square of the spread. One point 1e3 m away moves the
#: posterior in a 0.3 m workspace by < 4e-5 even at the smallest lengthscale bound (5 mm); at 1e6 m
#: by up to 5e-2, and from ~1e8 m the factorisation fails. 1 km leaves any real workspace inside.
POINT_LIMIT_M = 1e3
#: the largest |label|. The pipeline's labels lie in [-1, 1] (eqs. 2-3: Y in [0, 1] and 2Y - 1;
#: visual labels 0 and 1; goal seeds 1); the data set accepts up to 1e3 so that regression tests
#: with other implicit functions fit, and refuses anything beyond as a unit or sign error.
LABEL_LIMIT = 1e3


def validate_points_labels(
    points: torch.Tensor, labels: torch.Tensor, what: str = "update"
) -> tuple[torch.Tensor, torch.Tensor]:
    """Check a batch before anything is stored; return float64 copies.

    Checks: shapes (m, 3) / (m,) with m >= 1; finite values; every coordinate within
    :data:`POINT_LIMIT_M` and every label within :data:`LABEL_LIMIT` (see there for why).

    Raises:
        ValueError: naming ``what`` (``"update"``, ``"add"``, ``"state"``) and the problem.
    """
    points = torch.as_tensor(points)
    labels = torch.as_tensor(labels)
    if points.ndim != 2 or points.shape[-1] != 3:
        raise ValueError(f"{what}: points must have shape (m, 3), got {tuple(points.shape)}")
    if labels.ndim != 1:
        raise ValueError(f"{what}: labels must have shape (m,), got {tuple(labels.shape)}")
    if points.shape[0] != labels.shape[0]:
        raise ValueError(
            f"{what}: {points.shape[0]} points but {labels.shape[0]} labels (shapes must match)"
        )
    if points.shape[0] == 0:
        raise ValueError(f"{what}: empty update (no points)")
    if points.is_complex() or labels.is_complex():
        raise ValueError(f"{what}: points and labels must be real numbers")
    if not torch.isfinite(points).all():
        raise ValueError(f"{what}: points contain NaN or infinite values")
    if not torch.isfinite(labels).all():
        raise ValueError(f"{what}: labels contain NaN or infinite values")
    points, labels = points.to(torch.float64), labels.to(torch.float64)
    far = points.abs().amax(-1) > POINT_LIMIT_M
    if far.any():
        i = int(far.nonzero()[0])
        raise ValueError(
            f"{what}: point {i} {points[i].tolist()} lies outside |x| <= {POINT_LIMIT_M:g} m "
            f"({int(far.sum())} such points; positions are in metres in the workspace frame)"
        )
    big = labels.abs() > LABEL_LIMIT
    if big.any():
        i = int(big.nonzero()[0])
        raise ValueError(
            f"{what}: label {i} = {float(labels[i]):g} lies outside [-{LABEL_LIMIT:g}, "
            f"{LABEL_LIMIT:g}] ({int(big.sum())} such labels; the paper's labels are in [-1, 1])"
        )
    return points, labels


def check_point_cloud(cloud: np.ndarray | torch.Tensor) -> np.ndarray:
    """Validate a scene point cloud: shape (P, 3), P >= 1, finite; return it as float64 numpy."""
    c = np.asarray(cloud.cpu() if torch.is_tensor(cloud) else cloud, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 3:
        raise ValueError(f"point cloud must have shape (P, 3), got {c.shape}")
    if c.shape[0] == 0:
        raise ValueError("point cloud is empty")
    if not np.isfinite(c).all():
        raise ValueError("point cloud contains NaN or infinite values")
    return c


class GPISData:
    """Labelled points with capacity and the diversity-preserving removal rule.

    Attributes:
        points: (N, 3) float64.
        labels: (N,) float64.
        pinned: (N,) bool, points that removal never touches.
        stamps: (N,) int64, insertion counter (age) used to break ties.
    """

    def __init__(self, capacity: int, device: torch.device | str = "cpu") -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, numbers.Integral) or capacity < 1:
            raise ValueError(f"capacity (D_max) must be an integer >= 1, got {capacity!r}")
        self.capacity = int(capacity)
        self.device = torch.device(device)
        self.points = torch.zeros(0, 3, dtype=torch.float64, device=self.device)
        self.labels = torch.zeros(0, dtype=torch.float64, device=self.device)
        self.pinned = torch.zeros(0, dtype=torch.bool, device=self.device)
        self.stamps = torch.zeros(0, dtype=torch.int64, device=self.device)
        self._counter = 0
        self.n_removed = 0

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def add(
        self, points: torch.Tensor, labels: torch.Tensor, pinned: bool = False, what: str = "add"
    ) -> torch.Tensor:
        """Append points (m, 3) with labels (m,); prune to capacity. Returns the removed indices.

        Raises:
            ValueError: data unchanged, the message starting with ``what`` (``GPIS.update``
                passes ``"update"``): empty, mismatched, non-finite or out-of-range input (see
                :func:`validate_points_labels`), or more pinned points than the capacity.
        """
        points, labels = validate_points_labels(points, labels, what)
        m = points.shape[0]
        n_pinned = int(self.pinned.sum()) + (m if pinned else 0)
        if n_pinned > self.capacity:
            raise ValueError(
                f"{what}: would pin {n_pinned} points, more than the capacity D_max={self.capacity}"
            )
        stamps = torch.arange(self._counter, self._counter + m, device=self.device)
        self._counter += m
        self.points = torch.cat([self.points, points.to(self.device)])
        self.labels = torch.cat([self.labels, labels.to(self.device)])
        self.pinned = torch.cat(
            [self.pinned, torch.full((m,), pinned, dtype=torch.bool, device=self.device)]
        )
        self.stamps = torch.cat([self.stamps, stamps])
        return self._prune()

    def _prune(self) -> torch.Tensor:
        excess = len(self) - self.capacity
        if excess <= 0:
            return torch.zeros(0, dtype=torch.int64, device=self.device)
        ybar = self.labels.mean()
        dev = (self.labels - ybar).abs()
        # Order by (pinned last, |y - ybar| ascending, age ascending); the first `excess` go.
        # Two stable sorts: by age first (already ascending), then by deviation.
        dev = torch.where(self.pinned, torch.full_like(dev, float("inf")), dev)
        order = torch.argsort(self.stamps, stable=True)
        order = order[torch.argsort(dev[order], stable=True)]
        remove = order[:excess]
        keep = torch.ones(len(self), dtype=torch.bool, device=self.device)
        keep[remove] = False
        self.points, self.labels = self.points[keep], self.labels[keep]
        self.pinned, self.stamps = self.pinned[keep], self.stamps[keep]
        self.n_removed += excess
        return remove

    def snapshot(self) -> tuple[object, ...]:
        """The current state, for :meth:`restore` (e.g. when a refit after :meth:`add` fails).

        Cheap (no copies): every change here replaces the tensors instead of writing into them.
        """
        return (self.points, self.labels, self.pinned, self.stamps, self._counter, self.n_removed)

    def restore(self, snap: tuple[object, ...]) -> None:
        """Go back to a :meth:`snapshot` of this data set."""
        (self.points, self.labels, self.pinned, self.stamps, self._counter, self.n_removed) = snap

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {
            "points": self.points.cpu(),
            "labels": self.labels.cpu(),
            "pinned": self.pinned.cpu(),
            "stamps": self.stamps.cpu(),
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        """Restore :meth:`state_dict` output (arrays or tensors); validated, data unchanged on error."""
        pts = torch.as_tensor(np.asarray(state["points"]), dtype=torch.float64)
        if pts.shape[0] == 0:
            pts = pts.reshape(0, 3)
        lab = torch.as_tensor(np.asarray(state["labels"]), dtype=torch.float64)
        pin = torch.as_tensor(np.asarray(state["pinned"]), dtype=torch.bool)
        stamps = torch.as_tensor(np.asarray(state["stamps"]), dtype=torch.int64)
        n = pts.shape[0]
        if n:
            validate_points_labels(pts, lab, "state")
        if pin.shape != (n,) or stamps.shape != (n,) or lab.shape != (n,):
            raise ValueError(
                f"state: {n} points but labels {tuple(lab.shape)}, pinned {tuple(pin.shape)}, "
                f"stamps {tuple(stamps.shape)}"
            )
        if n > self.capacity:
            raise ValueError(f"state holds {n} points, more than the capacity D_max={self.capacity}")
        dev = self.device
        self.points, self.labels = pts.to(dev), lab.to(dev)
        self.pinned, self.stamps = pin.to(dev), stamps.to(dev)
        self._counter = int(stamps.max()) + 1 if n else 0
