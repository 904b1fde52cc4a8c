"""A synthetic GPIS problem of the rope task's shape, for benchmarks and tests (not the MuJoCo task).

Scene (metres): a floor (z = 0), a hook made of a pole (x = -0.15, y = 0, z in [0, 0.5]) and an
arm along +x at z in [0.45, 0.49] that ends at x = 0.1. A rope of 25 links (0.5 m, along y,
sagging) starts under the arm, is lifted until its middle touches the arm, and then slides along
under it toward the arm's end. Each control step adds 25 points like the rope's dynamics labels:
~half the links as visited points (label 1) and the rest as predicted points one step ahead,
labelled like eq. 2's ratio (1 - 0.3 |N(0, 1)| in free space, near 0 at contact, negative
inside the hook).
The voxel prior (Table II, rope: occupied -1, free and outside +1) is built from a point cloud of
the floor, the pole and the arm. Queries are K x T x n MPPI-like rollouts of the current rope:
the two grippers' positions take random-walk steps (plus a drift up and along +x) and each link
moves with the interpolation of the two.
"""

from __future__ import annotations

import math

import torch

from online_gpis.gpis.prior import VoxelGridPrior

_F64 = torch.float64
#: boxes (lo, hi) of the scene: floor, pole, arm
BOXES = (
    ((-0.5, -0.5, -0.02), (0.6, 0.5, 0.0)),
    ((-0.17, -0.02, 0.0), (-0.13, 0.02, 0.49)),
    ((-0.17, -0.02, 0.45), (0.10, 0.02, 0.49)),
)


def hook_sdf(p: torch.Tensor) -> torch.Tensor:
    """Signed distance (approximate inside) of points (..., 3) to the union of the boxes."""
    out = []
    for lo, hi in BOXES:
        lo_t, hi_t = torch.tensor(lo, dtype=p.dtype), torch.tensor(hi, dtype=p.dtype)
        c, h = (lo_t + hi_t) / 2, (hi_t - lo_t) / 2
        d = (p - c).abs() - h
        out.append(d.clamp_min(0).norm(dim=-1) + d.max(-1).values.clamp_max(0))
    return torch.stack(out, -1).min(-1).values


def hook_cloud(spacing: float = 0.01) -> torch.Tensor:
    """A point cloud (P, 3) on the boxes' surfaces (the top of the floor, all faces of the hook)."""
    pts = []
    for lo, hi in BOXES:
        axes = [torch.arange(a, b + 1e-9, spacing, dtype=_F64) for a, b in zip(lo, hi, strict=True)]
        g = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        lo_t, hi_t = torch.tensor(lo, dtype=_F64), torch.tensor(hi, dtype=_F64)
        on_face = ((g - lo_t).abs() < spacing / 2) | ((g - hi_t).abs() < spacing / 2)
        pts.append(g[on_face.any(-1)])
    return torch.cat(pts)


def voxel_prior(voxel_size: float = 0.02) -> VoxelGridPrior:
    return VoxelGridPrior.from_point_cloud(
        hook_cloud(), voxel_size, bounds=((-0.5, -0.5, -0.05), (0.6, 0.5, 0.8))
    )


def _rope(ends: torch.Tensor, n: int = 25, length: float = 0.5, sag: float = 0.06) -> torch.Tensor:
    """Link positions (..., n, 3) of a rope along y whose ends are at height ``ends[..., 2]``
    (centred at ``ends[..., :2]``), sagging in z; links under the arm stay below it (contact)."""
    s = torch.linspace(-0.5, 0.5, n, dtype=_F64)
    off = torch.stack([torch.zeros_like(s), length * s, -sag * (1 - 4 * s * s)], -1)
    p = ends[..., None, :] + off
    lo, hi = BOXES[2]
    under = (p[..., 0] > lo[0] - 0.01) & (p[..., 0] < hi[0] + 0.01) & (p[..., 1].abs() < 0.08)
    top = lo[2] - 0.003 - 0.3 * (p[..., 1].abs() - 0.02).clamp_min(0)  # draped under the arm
    return torch.where(under[..., None], torch.cat([p[..., :2], p[..., 2:].clamp_max(top[..., None])], -1), p)


def _centre_path(steps: int) -> torch.Tensor:
    """The rope ends' centre at every step: up past the arm for 60 % of the steps (the middle
    catches under it), then along +x under the arm."""
    t = torch.arange(steps + 1, dtype=_F64) / steps
    rise = (t / 0.6).clamp(max=1.0)
    slide = ((t - 0.6) / 0.4).clamp(min=0.0)
    x = -0.05 + 0.12 * slide
    z = 0.36 + 0.15 * rise + 0.005 * torch.sin(40 * t)
    return torch.stack([x, 0.01 * torch.sin(7 * t), z], -1)


def make_rope_problem(
    n_train: int = 3000, k: int = 300, t: int = 25, n: int = 25, seed: int = 0
) -> dict[str, torch.Tensor | VoxelGridPrior]:
    """Training points (N, 3), labels (N,), rollouts (K, T + 1, n, 3) and the voxel prior."""
    g = torch.Generator().manual_seed(seed)
    steps = math.ceil(n_train / n)
    centres = _centre_path(steps)
    links = _rope(centres)  # (steps + 1, n, 3)
    links = links + 0.002 * torch.randn(links.shape, generator=g, dtype=_F64)
    pts, labs = [], []
    for i in range(steps):
        visited = torch.rand(n, generator=g) < 0.5
        cur, nxt = links[i], links[i + 1]
        # predicted points: one (larger) nominal step ahead, upward and along the motion
        pred = nxt + (nxt - cur) + torch.tensor([0.0, 0.0, 0.01], dtype=_F64)
        p = torch.where(visited[:, None], nxt, pred)
        sdf = hook_sdf(p)
        # eq. 2's ratio in free space is not exactly 1 (model error): 1 - 0.3 |N(0, 1)|
        free = (1.0 - 0.3 * torch.randn(n, generator=g, dtype=_F64).abs()).clamp_min(0.0)
        pred_lab = torch.minimum(free, (sdf / 0.02).clamp(-1.0, 1.0))
        lab = torch.where(visited, torch.ones(n, dtype=_F64), pred_lab)
        pts.append(p)
        labs.append(lab)
    x = torch.cat(pts)[-n_train:]
    y = torch.cat(labs)[-n_train:]
    # rollouts of the current rope: each gripper (the two rope ends) takes random-walk steps
    cur = links[-1]  # (n, 3)
    drift = torch.tensor([0.002, 0.0, 0.002], dtype=_F64)
    dl = (0.006 * torch.randn(k, t, 3, generator=g, dtype=_F64) + drift).cumsum(1)
    dr = (0.006 * torch.randn(k, t, 3, generator=g, dtype=_F64) + drift).cumsum(1)
    w = torch.linspace(0.0, 1.0, n, dtype=_F64)[:, None]
    disp = (1 - w) * dl[:, :, None] + w * dr[:, :, None]  # (K, T, n, 3)
    roll = cur + disp
    traj = torch.cat([cur.expand(k, 1, n, 3), roll], 1)  # (K, T + 1, n, 3)
    return {"x": x, "y": y, "traj": traj, "prior": voxel_prior(), "current": cur}
