"""The partial-view SDF baseline (paper IV.B): MPPI whose collision cost comes from a signed
distance field of the environment built once from the camera's partial view P, never adapted.

The field: P's points are voxelised (a voxel holding a point is occupied); scipy's exact
Euclidean distance transform (``scipy.ndimage.distance_transform_edt``) gives every free voxel its
distance to the nearest occupied one and every occupied voxel its distance to the nearest free
one, so ``sdf = d_out - d_in`` (m, voxel centres). Queries read it by trilinear interpolation
(a compiled loop on the CPU, ``grid_sample`` elsewhere); outside the grid the field is "far"
(+inf). What the camera did not see (the hook's top behind the barrier) is free space to this
planner, which is why it fails (paper: 0/30).

The cost per rollout: eq. 4's goal cost plus ``C`` per (t, component) whose field value is at or
below ``margin_m`` (the rope's radius: link centres closer than that touch the surface).
"""

from __future__ import annotations

import ctypes
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from online_gpis import native
from online_gpis.config import check
from online_gpis.control.base import Controller
from online_gpis.control.costs import collision_cost, component_trajectories, goal_cost
from online_gpis.control.mppi import MPPIConfig, make_mppi
from online_gpis.control.settings import ControlBinding, ControlSettings
from online_gpis.gpis.data import check_point_cloud

_TRILINEAR = r"""
#include <math.h>
/* Trilinear look-up of a field v (ni, nj, nk), C order, at points p (m, 3): grid index coordinates
   g = p * a + b; corners off the grid read "far"; a result above far / 2 is +inf (off the grid).
   The same arithmetic as grid_sample(align_corners=True) on v - far with zero padding, plus far. */
#define TRI(T, NAME)                                                                          \
void NAME(const T *p, long m, const T *v, long ni, long nj, long nk, const T *a, const T *b,  \
          T far, T *out) {                                                                  \
    for (long r = 0; r < m; ++r) {                                                          \
        T g[3];                                                                             \
        for (int c = 0; c < 3; ++c) g[c] = p[3 * r + c] * a[c] + b[c];                      \
        if (isnan(g[0]) || isnan(g[1]) || isnan(g[2])) { out[r] = NAN; continue; }          \
        if (!(g[0] > -1 && g[0] < ni && g[1] > -1 && g[1] < nj && g[2] > -1 && g[2] < nk)) {  \
            out[r] = INFINITY; continue;                                                    \
        }                                                                                   \
        T f0 = floor(g[0]), f1 = floor(g[1]), f2 = floor(g[2]);                              \
        long i0 = (long)f0, j0 = (long)f1, k0 = (long)f2;                                   \
        T t0 = g[0] - f0, t1 = g[1] - f1, t2 = g[2] - f2, acc = 0;                          \
        for (int di = 0; di < 2; ++di) {                                                    \
            long i = i0 + di; if (i < 0 || i >= ni) continue;                               \
            T wi = di ? t0 : 1 - t0;                                                        \
            for (int dj = 0; dj < 2; ++dj) {                                                \
                long j = j0 + dj; if (j < 0 || j >= nj) continue;                           \
                T wij = wi * (dj ? t1 : 1 - t1);                                            \
                const T *row = v + (i * nj + j) * nk;                                       \
                if (k0 >= 0) acc += wij * (1 - t2) * (row[k0] - far);                       \
                if (k0 + 1 < nk) acc += wij * t2 * (row[k0 + 1] - far);                     \
            }                                                                               \
        }                                                                                   \
        T res = acc + far;                                                                  \
        out[r] = res > far / 2 ? INFINITY : res;                                            \
    }                                                                                       \
}
TRI(float, sdf_trilinear_f32)
TRI(double, sdf_trilinear_f64)
"""
_P, _L = ctypes.c_void_p, ctypes.c_long


def _trilinear_lib() -> ctypes.CDLL | None:
    """The compiled look-up (``online_gpis.native``), or None (then grid_sample runs)."""
    sig = {
        f"sdf_trilinear_{t}": [_P, _L, _P, _L, _L, _L, _P, _P, ct, _P]
        for t, ct in (("f32", ctypes.c_float), ("f64", ctypes.c_double))
    }
    return native.load("sdf_trilinear", _TRILINEAR, sig, _trilinear_self_test)[0]


def _trilinear_self_test(lib: ctypes.CDLL) -> None:
    from scipy.ndimage import map_coordinates

    rng = np.random.default_rng(0)
    v = rng.normal(size=(5, 6, 7))
    g = rng.uniform(0, 1, (200, 3)) * (np.array(v.shape) - 1)
    ref = map_coordinates(v, g.T, order=1, prefilter=False)
    for dtype, ct, tol in ((np.float32, ctypes.c_float, 1e-5), (np.float64, ctypes.c_double, 1e-12)):
        vv, pts = np.ascontiguousarray(v, dtype), np.ascontiguousarray(g, dtype)
        a, b = np.ones(3, dtype), np.zeros(3, dtype)
        out = np.empty(200, dtype)
        fn = lib.sdf_trilinear_f32 if dtype == np.float32 else lib.sdf_trilinear_f64
        fn(
            pts.ctypes.data,
            200,
            vv.ctypes.data,
            *v.shape,
            a.ctypes.data,
            b.ctypes.data,
            ct(10.0),
            out.ctypes.data,
        )
        if not np.abs(out - ref).max() <= tol:
            raise RuntimeError(f"self-test failed ({dtype.__name__}): error {np.abs(out - ref).max():.2e}")


@dataclass(frozen=True)
class PartialSDFConfig:
    """The field's resolution and the collision margin."""

    voxel_size: float = 0.02
    #: a rollout point whose field value is <= margin_m is in collision (m)
    margin_m: float = 0.01

    def __post_init__(self) -> None:
        check(self.voxel_size > 0, f"voxel_size must be > 0, got {self.voxel_size}")
        check(self.margin_m >= 0, f"margin_m must be >= 0, got {self.margin_m}")


class VoxelSDF:
    """A signed distance field on a voxel grid, built from a point cloud.

    Args:
        cloud: (P, 3) points (m).
        voxel_size: edge length (m).
        bounds: (lo (3,), hi (3,)) corners of the grid; default: the cloud's box padded by 2 voxels.
        compiled: look up with the compiled loop on the CPU when it is available (else grid_sample).
    """

    def __init__(
        self,
        cloud: np.ndarray,
        voxel_size: float,
        bounds: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None,
        compiled: bool = True,
    ) -> None:
        from scipy.ndimage import distance_transform_edt

        self.compiled = compiled
        c = check_point_cloud(cloud)
        if not voxel_size > 0:
            raise ValueError(f"voxel_size must be > 0, got {voxel_size}")
        if bounds is None:
            lo, hi = c.min(0) - 2 * voxel_size, c.max(0) + 2 * voxel_size
        else:
            lo, hi = np.asarray(bounds[0], dtype=np.float64), np.asarray(bounds[1], dtype=np.float64)
            if not (hi > lo).all():
                raise ValueError(f"SDF bounds need hi > lo, got {lo.tolist()} {hi.tolist()}")
        dims = np.maximum(np.ceil((hi - lo) / voxel_size).astype(int), 1)
        occ = np.zeros(tuple(dims), dtype=bool)
        idx = np.floor((c - lo) / voxel_size).astype(int)
        ok = ((idx >= 0) & (idx < dims)).all(1)
        if not ok.any():
            raise ValueError("no point of the cloud lies inside the SDF bounds")
        occ[tuple(idx[ok].T)] = True
        d_out = distance_transform_edt(~occ) * voxel_size  # free voxels: to the nearest occupied
        d_in = distance_transform_edt(occ) * voxel_size  # occupied voxels: to the nearest free
        self.values = torch.as_tensor(d_out - d_in, dtype=torch.float64)  # (I, J, K)
        self.origin = torch.as_tensor(lo + 0.5 * voxel_size, dtype=torch.float64)  # centre of [0,0,0]
        self.voxel_size = float(voxel_size)
        self.dims = torch.as_tensor(dims)
        # grid_sample's (D, H, W) = (z, y, x) layout, shifted by -FAR so that its zero padding
        # reads FAR (free) off the grid; x -> align_corners coordinates is one affine map a x + b
        self._dhw = (self.values - self.FAR).permute(2, 1, 0).contiguous()[None, None]
        span = (self.dims.to(torch.float64) - 1).clamp_min(1) * self.voxel_size
        self._a = 2.0 / span
        self._b = -self.origin * self._a - 1.0
        self._cast: dict[tuple[Any, torch.dtype], tuple[torch.Tensor, ...]] = {}

    #: the field's value off the grid (m): reported as +inf
    FAR = 10.0

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """Field values (...) at x (..., 3) by trilinear interpolation; +inf off the grid (within
        one voxel outside its faces the value blends with it). On the CPU a compiled loop
        (``online_gpis.native``; 3x faster than ``grid_sample`` on a plan's 11.25 M points,
        ``benchmarks/bench_partial_sdf.py``, the same values to rounding) when available and
        ``self.compiled``; elsewhere one fused ``grid_sample``."""
        if self.compiled and x.device.type == "cpu" and x.dtype in (torch.float32, torch.float64):
            lib = _trilinear_lib()
            if lib is not None:
                return self._lookup_compiled(lib, x)
        import torch.nn.functional as F

        key = (x.device, x.dtype)
        if key not in self._cast:
            parts = (self._dhw, self._a, self._b)
            self._cast[key] = tuple(t.to(device=x.device, dtype=x.dtype) for t in parts)
        vals, a, b = self._cast[key]
        grid = torch.addcmul(b, x, a).reshape(1, -1, 1, 1, 3)  # (x, y, z) -> (W, H, D)
        out = F.grid_sample(vals, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
        out = out.reshape(x.shape[:-1]).add_(self.FAR)
        return out.masked_fill_(out > 0.5 * self.FAR, float("inf"))

    def _lookup_compiled(self, lib: ctypes.CDLL, x: torch.Tensor) -> torch.Tensor:
        key = ("native", x.dtype)
        if key not in self._cast:
            inv = 1.0 / self.voxel_size
            a = torch.full((3,), inv, dtype=x.dtype)
            self._cast[key] = (self.values.to(x.dtype).contiguous(), a, (-self.origin * inv).to(x.dtype))
        vals, a, b = self._cast[key]
        p = x.reshape(-1, 3).contiguous()
        out = torch.empty(p.shape[0], dtype=x.dtype)
        f32 = x.dtype == torch.float32
        fn, ct = (lib.sdf_trilinear_f32, ctypes.c_float) if f32 else (lib.sdf_trilinear_f64, ctypes.c_double)
        ni, nj, nk = vals.shape
        isz = p.element_size()

        def run(lo: int, hi: int) -> None:
            fn(
                p.data_ptr() + 3 * lo * isz,
                hi - lo,
                vals.data_ptr(),
                ni,
                nj,
                nk,
                a.data_ptr(),
                b.data_ptr(),
                ct(self.FAR),
                out.data_ptr() + lo * isz,
            )

        native.run_rows(p.shape[0], torch.get_num_threads(), run, min_rows=1 << 14)
        return out.reshape(x.shape[:-1])


class PartialSDFController(Controller):
    """MPPI on J = J_g + C * #(t, i: sdf(x_t^i) <= margin), the field fixed from P.

    Args:
        dynamics: nominal f (B, nx), (B, nu) -> (B, nx).
        components: (..., nx) -> (..., n, 3).
        goals: (g, 3); goal_idx: (g,).
        sdf: the field.
        nx: state size; mppi_cfg: MPPI (paper: K 3000, T 150); c, r_g, eta: cost weights (eq. 4, 6).
    """

    def __init__(
        self,
        dynamics: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        components: Callable[[torch.Tensor], torch.Tensor],
        goals: torch.Tensor,
        goal_idx: torch.Tensor,
        sdf: VoxelSDF,
        nx: int,
        mppi_cfg: MPPIConfig,
        c: float,
        r_g: float,
        eta: float,
        margin_m: float,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__()
        self.mppi_cfg = mppi_cfg
        self.device = torch.device(device)
        self.dtype = mppi_cfg.torch_dtype
        self.nx, self.nu = nx, mppi_cfg.nu
        self.f, self.components, self.sdf = dynamics, components, sdf
        self.goals = torch.as_tensor(goals, dtype=self.dtype, device=self.device).reshape(-1, 3)
        self.goal_idx = torch.as_tensor(goal_idx, dtype=torch.long, device=self.device).reshape(-1)
        self.c, self.r_g, self.eta, self.margin = float(c), float(r_g), float(eta), float(margin_m)
        self.mppi = make_mppi(mppi_cfg, nx, self._dynamics, self._cost, self.device)
        self._x0: torch.Tensor | None = None
        self._rollout_s = 0.0

    def _dynamics(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        t0 = time.perf_counter()
        out = self.f(x, u)
        self._rollout_s += time.perf_counter() - t0
        return out

    def _cost(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """states (M, K, T, nx) -> (M, K)."""
        m, k = states.shape[:2]
        traj = component_trajectories(self._x0, states, self.components)  # (MK, T + 1, n, 3)
        j_g = goal_cost(traj, self.goals, self.goal_idx, self.r_g, self.eta)
        field = self.sdf(traj[:, 1:]) - self.margin  # (MK, T, n)
        j_c = collision_cost(field, self.c)
        self._terms = {"J_g": j_g, "J_c": j_c}
        return (j_g + j_c).reshape(m, k)

    def reset(self, state: torch.Tensor) -> None:
        self.check_state(state, self.nx)
        self.mppi.reset()

    def observe(
        self, state: torch.Tensor, action: torch.Tensor, next_state: torch.Tensor, frame: Any = None
    ) -> None:
        """No online adaptation: the field stays what the partial view gave."""
        self.check_state(next_state, self.nx, "next_state")

    def command(self, state: torch.Tensor) -> torch.Tensor:
        state = self.check_state(state, self.nx)
        t0 = time.perf_counter()
        self._rollout_s = 0.0
        x = state.to(self.device, self.dtype)
        self._x0 = x.reshape(1, 1, 1, self.nx)
        with torch.no_grad():
            u = self.mppi.command(x)
        terms = {k: float((v * self.mppi.omega).sum()) for k, v in self._terms.items()}
        self.diagnostics.update(
            plan_s=time.perf_counter() - t0,
            rollout_s=self._rollout_s,
            **{f"cost_{k}": v for k, v in terms.items()},
        )
        return u.detach()


class PartialSDFSettings(ControlSettings, Protocol):
    """The run settings the partial-SDF factory reads: the common ones and its own section."""

    @property
    def partial_sdf(self) -> PartialSDFConfig: ...


def make_partial_sdf(cfg: PartialSDFSettings, binding: ControlBinding) -> PartialSDFController:
    """The baseline for a run config and a bound task with a camera: the field and margin of
    ``cfg.partial_sdf`` (defaults: 2 cm voxels, the rope GPIS's voxel prior grid, and a 1 cm
    margin, the rope's radius; ``--set partial_sdf.margin_m=...``), MPPI ``cfg.mppi`` (the rope
    room sets the paper's K 3000, T 150), ``C``, ``r_g``, ``eta`` from ``cfg.cost``."""
    if binding.scene_cloud is None:
        raise ValueError(f"the partial-SDF baseline needs the task's point cloud; {cfg.task!r} has no camera")
    pc = cfg.partial_sdf
    sdf = VoxelSDF(binding.scene_cloud, pc.voxel_size, bounds=binding.voxel_bounds)
    cc = cfg.cost
    return PartialSDFController(
        binding.dynamics,
        binding.components,
        binding.goals(),
        binding.goal_idx,
        sdf,
        binding.nx,
        cfg.mppi,
        c=cc.c,
        r_g=cc.r_g,
        eta=cc.eta,
        margin_m=pc.margin_m,
        device=cfg.device,
    )
