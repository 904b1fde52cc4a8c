"""The paper's MPC cost terms (III.B) as pure batched functions on rollouts.

Shapes: K samples, T horizon, n state components, g goals. Component trajectories are
``traj (K, T + 1, n, 3)`` with ``traj[:, 0]`` the current state (x_0) so that the step ``t``
motion ``x_t - x_{t-1}`` exists for every ``t = 1..T``. Every function returns ``(K,)``.

    J(tau) = J_g + alpha J_o + J_c + beta J_e

Their weights and the switches that define the methods are :class:`CostConfig`.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch

from online_gpis import native
from online_gpis.config import check


@dataclass(frozen=True)
class CostConfig:
    """Cost weights (Table II, peg column) and method switches."""

    alpha: float = 0.003
    beta: float = 0.6
    eta: float = 1.0
    c: float = 1000.0
    r_g: float = 0.02
    #: re-choose the exploration component every T_e steps
    t_e: int = 1
    #: False: the no-uncertainty ablation (no J_e, mean instead of mu + Z sigma)
    use_uncertainty: bool = True
    #: False: plain MPPI on the goal cost (no GPIS terms, no learning)
    use_gpis: bool = True
    #: variance of J_e: "all" (exact float64), "fast" (float32 solves, exact float64 wherever
    #: the collision indicator can fire) or "local" (conditioned on the nearest training points:
    #: an upper bound of the exact variance, error in docs/gpis.md); see GPIS.posterior
    exploration_var: Literal["all", "fast", "local"] = "fast"
    #: eq. 5's evaluation: "torch" (batched matmuls, the peg's default) or "compiled" (one pass per
    #: (rollout point, obstacle point) pair on the CPU, costs.obstacle_cost(compiled=True): the
    #: same sums to rounding, not bit-identical; tens of times faster at the rope's size)
    obstacle_kernel: Literal["torch", "compiled"] = "torch"

    def __post_init__(self) -> None:
        check(self.alpha >= 0 and self.beta >= 0, "alpha and beta must be >= 0")
        check(self.c >= 0, f"c must be >= 0, got {self.c}")
        check(self.r_g > 0, f"r_g must be > 0, got {self.r_g}")
        check(self.t_e >= 1, f"t_e must be >= 1, got {self.t_e}")
        check(
            self.obstacle_kernel in ("torch", "compiled"),
            f"obstacle_kernel must be 'torch' or 'compiled', got {self.obstacle_kernel!r}",
        )


def component_trajectories(
    x0: torch.Tensor, states: torch.Tensor, components: Callable[[torch.Tensor], torch.Tensor]
) -> torch.Tensor:
    """The costs' input from pytorch_mppi's rollouts: the start state prepended, mapped to components.

    Args:
        x0: (nx,) or (1, 1, 1, nx) the state the plan starts from.
        states: (M, K, T, nx) rollout states (pytorch_mppi's terminal-cost input).
        components: (..., nx) -> (..., n, 3).

    Returns:
        (M K, T + 1, n, 3), step 0 the start.
    """
    m, k, t, nx = states.shape
    full = torch.cat([x0.reshape(1, 1, 1, nx).expand(m, k, 1, nx), states], dim=2)
    return components(full.reshape(m * k, t + 1, nx))


def goal_cost(
    traj: torch.Tensor, goals: torch.Tensor, goal_idx: torch.Tensor, r_g: float, eta: float
) -> torch.Tensor:
    """Eq. (4): sum_t ( -eta * 1[all goal components within r_g] + sum_i d(G_i, x_t^i) ).

    Args:
        traj: (K, T + 1, n, 3); only steps 1..T are charged.
        goals: (g, 3) goal positions.
        goal_idx: (g,) long, the component each goal belongs to.
    """
    x = traj[:, 1:, goal_idx]  # (K, T, g, 3)
    d = (x - goals).norm(dim=-1)  # (K, T, g)
    inside = (d < r_g).all(dim=-1)  # (K, T)
    return (d.sum(-1) - eta * inside.to(d.dtype)).sum(-1)


def obstacle_alignment(step: torch.Tensor, obstacle_grads: torch.Tensor) -> torch.Tensor:
    """Eq. 5's align(): max(cos(step, -grad GPIS(o)), 0) for every step and obstacle point.

    Args:
        step: (..., 3) rollout steps x_t - x_{t-1}; obstacle_grads: (|O|, 3).

    Returns:
        (..., |O|).
    """
    step_dir = step / step.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    inward = -obstacle_grads / obstacle_grads.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return (step_dir @ inward.T).clamp_min(0.0)


#: relative rounding accepted in eq. 5's matmul-form squared distances (see obstacle_cost)
_REFINE = 1e-4
#: (rollout point, obstacle point) pairs per chunk of eq. 5: whole samples, so that the
#: (K, T, n, |O|) temporaries stay near 16 MB in float32 at the rope's 187,500 rollout points
OBSTACLE_CHUNK_PAIRS = 1 << 22


_EQ5 = r"""
/* Eq. 5's inner sums, one pass per (rollout point, obstacle point) pair:
   out[r] = sum_o max(v_r . w_o, 0) / max(|x_r - o|^2, min_d2), with v_r the unit step direction,
   w_o the unit inward normal, obstacles and normals as (3, q) rows. */
#define EQ5(T, NAME)                                                                         \
void NAME(const T *x, const T *v, long p, const T *o, const T *w, long q, T min_d2, T *out) { \
    const T *o0 = o, *o1 = o + q, *o2 = o + 2 * q, *w0 = w, *w1 = w + q, *w2 = w + 2 * q;       \
    for (long r = 0; r < p; ++r) {                                                           \
        const T x0 = x[3 * r], x1 = x[3 * r + 1], x2 = x[3 * r + 2];                          \
        const T v0 = v[3 * r], v1 = v[3 * r + 1], v2 = v[3 * r + 2];                          \
        T acc = 0;                                                                           \
        _Pragma("omp simd reduction(+:acc)")                                                 \
        for (long j = 0; j < q; ++j) {                                                       \
            T a = v0 * w0[j] + v1 * w1[j] + v2 * w2[j];                                       \
            T d0 = x0 - o0[j], d1 = x1 - o1[j], d2 = x2 - o2[j];                              \
            T dd = d0 * d0 + d1 * d1 + d2 * d2;                                               \
            acc += (a > 0 ? a : 0) / (dd > min_d2 ? dd : min_d2);                             \
        }                                                                                    \
        out[r] = acc;                                                                        \
    }                                                                                        \
}
EQ5(float, eq5_f32)
EQ5(double, eq5_f64)
"""
_P, _L = ctypes.c_void_p, ctypes.c_long


def _eq5_self_test(lib: ctypes.CDLL) -> None:
    g = torch.Generator().manual_seed(0)
    traj = torch.randn(7, 6, 2, 3, generator=g, dtype=torch.float64)
    o, og = (torch.randn(50, 3, generator=g, dtype=torch.float64) for _ in range(2))
    ref = obstacle_cost(traj, o, og)
    for dtype, tol in ((torch.float32, 1e-4), (torch.float64, 1e-10)):
        got = _obstacle_cost_compiled(lib, traj.to(dtype), o.to(dtype), og.to(dtype), 1e-3).double()
        if not ((got - ref).abs() <= tol * ref.abs().clamp_min(1e-9)).all():
            raise RuntimeError(f"self-test failed ({dtype}): {got.tolist()} against {ref.tolist()}")


def _eq5_lib() -> ctypes.CDLL | None:
    """The compiled eq. 5 loop (``online_gpis.native``), or None (then the torch path runs)."""
    sig = {"eq5_f32": [_P, _P, _L, _P, _P, _L, ctypes.c_float, _P],
           "eq5_f64": [_P, _P, _L, _P, _P, _L, ctypes.c_double, _P]}
    return native.load("eq5", _EQ5, sig, _eq5_self_test)[0]


def _obstacle_cost_compiled(
    lib: ctypes.CDLL,
    traj: torch.Tensor,
    obstacles: torch.Tensor,
    obstacle_grads: torch.Tensor,
    min_dist: float,
) -> torch.Tensor:
    k = traj.shape[0]
    step = traj[:, 1:] - traj[:, :-1]
    v = (step / step.norm(dim=-1, keepdim=True).clamp_min(1e-12)).reshape(-1, 3).contiguous()
    x = traj[:, 1:].reshape(-1, 3).contiguous()
    w = (-obstacle_grads / obstacle_grads.norm(dim=-1, keepdim=True).clamp_min(1e-12)).T.contiguous()
    o = obstacles.T.contiguous()
    out = torch.empty(x.shape[0], dtype=traj.dtype)
    f32 = traj.dtype == torch.float32
    fn, ct = (lib.eq5_f32, ctypes.c_float) if f32 else (lib.eq5_f64, ctypes.c_double)
    isz = x.element_size()

    def run(lo: int, hi: int) -> None:
        fn(x.data_ptr() + 3 * lo * isz, v.data_ptr() + 3 * lo * isz, hi - lo, o.data_ptr(), w.data_ptr(),
           o.shape[1], ct(min_dist**2), out.data_ptr() + lo * isz)

    native.run_rows(x.shape[0], torch.get_num_threads(), run, min_rows=1024)
    return out.reshape(k, -1).sum(-1) / obstacles.shape[0]


def obstacle_cost(
    traj: torch.Tensor,
    obstacles: torch.Tensor,
    obstacle_grads: torch.Tensor,
    min_dist: float = 1e-3,
    chunk_pairs: int = OBSTACLE_CHUNK_PAIRS,
    compiled: bool = False,
) -> torch.Tensor:
    """Eq. (5): (1/|O|) sum_t sum_i sum_o align(x_{t-1}^i, x_t^i, o) / d(x_t^i, o)^2.

    ``align = max(cos(x_t - x_{t-1}, -grad GPIS(o)), 0)``; ``d`` is clamped below at ``min_dist``
    (m) so that a rollout passing through an obstacle point stays finite.

    Args:
        traj: (K, T + 1, n, 3).
        obstacles: (|O|, 3) obstacle points, obstacle_grads: (|O|, 3) GPIS gradients there.
        chunk_pairs: samples are evaluated in chunks of about this many pairs (at least one
            sample), which bounds the memory; each sample's value is the same as in one piece
            (tests/control/test_costs.py checks bit equality).
        compiled: on the CPU, evaluate the sums in one compiled pass per pair (``_EQ5``, built
            by ``online_gpis.native``; coordinate-wise distances, so no refinement is needed)
            when it is available. The same eq. 5 to rounding (relative differences ~1e-6 per
            sample against this path's ~1e-4 bound), but not bit-identical to it.
    """
    k = traj.shape[0]
    n_obs = obstacles.shape[0]
    step = traj[:, 1:] - traj[:, :-1]  # (K, T, n, 3)
    if n_obs == 0 or step.numel() == 0:  # no obstacles, no rollouts, no steps or no components
        return traj.new_zeros(k)
    if compiled and traj.device.type == "cpu" and traj.dtype in (torch.float32, torch.float64):
        lib = _eq5_lib()
        if lib is not None:
            return _obstacle_cost_compiled(lib, traj, obstacles, obstacle_grads, min_dist)
    # squared distances by one matmul, |x|^2 + |o|^2 - 2 x.o, on coordinates centred on the
    # obstacles; its rounding is absolute, ~eps (|x|^2 + |o|^2), so the rollout points with a pair
    # closer than eps / _REFINE times that (the pairs that dominate 1 / d^2) get their rows
    # recomputed as |x - o|^2: every pair's relative error stays below ~_REFINE in any dtype
    # and scene size
    c = obstacles.mean(0)
    x = traj[:, 1:] - c  # (K, T, n, 3)
    o = obstacles - c
    x2 = (x * x).sum(-1, keepdim=True)  # (K, T, n, 1)
    o2 = (o * o).sum(-1)  # (|O|,)
    tol = (torch.finfo(x2.dtype).eps / _REFINE) * (x2.amax() + o2.amax())  # over all samples
    per = max(1, step[0].numel() // 3 * n_obs)  # pairs per sample
    kc = max(1, chunk_pairs // per)
    if kc >= k:
        return _obstacle_chunk(step, x, x2, o, o2, obstacle_grads, tol, min_dist)
    out = traj.new_empty(k)
    for k0 in range(0, k, kc):
        k1 = min(k0 + kc, k)
        out[k0:k1] = _obstacle_chunk(
            step[k0:k1], x[k0:k1], x2[k0:k1], o, o2, obstacle_grads, tol, min_dist
        )
    return out


def _obstacle_chunk(
    step: torch.Tensor,
    x: torch.Tensor,
    x2: torch.Tensor,
    o: torch.Tensor,
    o2: torch.Tensor,
    obstacle_grads: torch.Tensor,
    tol: torch.Tensor,
    min_dist: float,
) -> torch.Tensor:
    """Eq. 5 for a chunk of samples: steps (k, T, n, 3), centred points x (k, T, n, 3) with
    squared norms x2 (k, T, n, 1), centred obstacles o (|O|, 3), o2 (|O|,); -> (k,)."""
    n_obs = o.shape[0]
    align = obstacle_alignment(step, obstacle_grads)  # (k, T, n, |O|)
    d2 = torch.addmm(o2, x.reshape(-1, 3), o.T, alpha=-2.0).reshape(*x.shape[:-1], n_obs)
    d2.add_(x2)  # (k, T, n, |O|)
    near = (d2.amin(-1) < tol).nonzero(as_tuple=True)  # rollout points (k, T, n) near an obstacle
    if near[0].numel():
        d2[near] = (x[near].unsqueeze(-2) - o).square().sum(-1)  # (m, |O|)
    d2.clamp_min_(min_dist**2)
    return (align.div_(d2)).sum(dim=(1, 2, 3)) / n_obs


def collision_cost(upper: torch.Tensor, c: float) -> torch.Tensor:
    """Eq. (6): C * number of (t, i) whose upper bound (or mean, ablation) is <= 0.

    Args:
        upper: (K, T, n) GPIS(x_t^i) + Z sigma_t at rollout steps 1..T.
    """
    return c * (upper <= 0).to(upper.dtype).sum(dim=(1, 2))


def exploration_cost(var_s: torch.Tensor) -> torch.Tensor:
    """J_e = -sum_t sigma_t^2 of the chosen component s.

    Args:
        var_s: (K, T) posterior variance of component s at rollout steps 1..T.
    """
    return -var_s.sum(-1)
