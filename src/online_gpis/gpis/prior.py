"""Prior mean functions of the GPIS: a constant, or a voxel grid built from a point cloud.

The GP models the residual ``y - m(x)``; the posterior mean is ``m(x) + k(x, X) alpha``. Both
priors are piecewise constant, so their gradient is zero almost everywhere and the GPIS gradient
is the GP part's gradient (the voxel grid's jumps are not differentiated).
"""

from __future__ import annotations

import numpy as np
import torch

from online_gpis.gpis.data import check_point_cloud


class ConstantPrior:
    """m(x) = value."""

    def __init__(self, value: float = 0.0) -> None:
        if not np.isfinite(value):
            raise ValueError(f"constant prior value must be finite, got {value}")
        self.value = float(value)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """x (..., 3) -> (...)."""
        return torch.full(x.shape[:-1], self.value, dtype=x.dtype, device=x.device)


class VoxelGridPrior:
    """Occupied voxels -> ``occupied_value`` (-1), free voxels -> ``free_value``; outside the grid
    -> ``outside_value`` (defaults to ``free_value``). Queried by indexing.

    Args:
        values: (I, J, K) grid of prior values.
        origin: (3,) world position of the grid's minimum corner.
        voxel_size: edge length (m).
    """

    def __init__(
        self,
        values: torch.Tensor,
        origin: torch.Tensor,
        voxel_size: float,
        outside_value: float,
    ) -> None:
        values = torch.as_tensor(values, dtype=torch.float64)
        if values.ndim != 3:
            raise ValueError(f"voxel grid must be 3-d, got shape {tuple(values.shape)}")
        if not voxel_size > 0:
            raise ValueError(f"voxel_size must be > 0, got {voxel_size}")
        self.values = values
        self.origin = torch.as_tensor(origin, dtype=torch.float64).reshape(3)
        self.voxel_size = float(voxel_size)
        self.outside_value = float(outside_value)
        self.shape = torch.tensor(values.shape)

    @classmethod
    def from_point_cloud(
        cls,
        cloud: np.ndarray | torch.Tensor,
        voxel_size: float,
        bounds: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None,
        occupied_value: float = -1.0,
        free_value: float = 1.0,
        outside_value: float | None = None,
    ) -> VoxelGridPrior:
        """Voxelise a point cloud (P, 3): a voxel holding >= 1 point is occupied.

        ``bounds`` = (lo, hi) corners of the grid; defaults to the cloud's bounding box padded by
        one voxel. Points outside the bounds are ignored.
        """
        c = torch.as_tensor(check_point_cloud(cloud))
        if not voxel_size > 0:
            raise ValueError(f"voxel_size must be > 0, got {voxel_size}")
        if bounds is None:
            lo = c.min(0).values - voxel_size
            hi = c.max(0).values + voxel_size
        else:
            lo = torch.as_tensor(bounds[0], dtype=torch.float64)
            hi = torch.as_tensor(bounds[1], dtype=torch.float64)
            if not (hi > lo).all():
                raise ValueError(f"voxel bounds need hi > lo, got lo={lo.tolist()} hi={hi.tolist()}")
        dims = torch.ceil((hi - lo) / voxel_size).long().clamp_min(1)
        values = torch.full(tuple(dims.tolist()), float(free_value), dtype=torch.float64)
        idx = torch.floor((c - lo) / voxel_size).long()
        ok = ((idx >= 0) & (idx < dims)).all(-1)
        idx = idx[ok]
        values[idx[:, 0], idx[:, 1], idx[:, 2]] = float(occupied_value)
        return cls(values, lo, voxel_size, free_value if outside_value is None else outside_value)

    def to(self, device: torch.device | str) -> VoxelGridPrior:
        return VoxelGridPrior(
            self.values.to(device), self.origin.to(device), self.voxel_size, self.outside_value
        )

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """x (..., 3) -> prior values (...)."""
        values = self.values.to(x.device)
        shape = self.shape.to(x.device)
        idx = torch.floor((x.to(torch.float64) - self.origin.to(x.device)) / self.voxel_size)
        idx = idx.long()
        inside = ((idx >= 0) & (idx < shape)).all(-1)
        idx = torch.where(inside.unsqueeze(-1), idx, torch.zeros_like(idx))
        out = values[idx[..., 0], idx[..., 1], idx[..., 2]]
        return torch.where(inside, out, torch.full_like(out, self.outside_value)).to(x.dtype)
