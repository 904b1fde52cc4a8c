"""TAMPC (Zhong, Zhang, Fazeli, Berenson, RA-L 2021), rebuilt from the facts in docs/tampc.md.

A controller for escaping traps in novel environments, on the same MPPI (pytorch_mppi) as the
GPIS method. Three modes:

``nominal``
    MPPI on goal cost + trap cost with the nominal dynamics f.
``local``
    entered when the normalised one-step error ``||(X_t - f(X_t-1, u_t-1)) / E||`` exceeds
    ``error_threshold`` with non-zero effort. The dynamics become ``f + GP`` (an online GP on
    f's error, sampled), each control sequence is rolled out ``rollout_samples`` times and
    the costs averaged. Left after ``leave_local_steps`` consecutive recognised steps.
``recovery``
    entered from local mode when stuck (the slowest window of planar motion since local start
    is below ``stuck_factor * v_nom``). One trap (state, action) is stored; MPPI runs a blend of
    two recovery costs (back to the last nominal states / to the states that moved most) with
    a short horizon, the blend chosen by a Thompson-sampled Kalman bandit. Left after
    ``recovery_exit_steps`` recognised steps, or once it moved farther than ``v_nom`` from the
    entry point and is slow, or after ``recovery_max_steps``; the trap weight is renormalised.

Trap cost per rollout step: ``w sum_traps min(1/d^2, cap) max(cos(u, u_trap), 0)``, d the planar
distance (state indices ``distance_idx``) from the state where u is applied to the trap state.

All rollout costs are batched over (M, K, T). Shapes: K samples, T horizon, M rollouts per
control sequence, nx state, nu control, p = len(distance_idx) planar coordinates.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import gpytorch
import torch
from linear_operator.utils.cholesky import psd_safe_cholesky
from linear_operator.utils.errors import NotPSDError
from pytorch_mppi import MPPI

from online_gpis.baselines.bandit import KalmanBandit, convex_arms
from online_gpis.config import check
from online_gpis.control.base import Controller
from online_gpis.control.mppi import MPPIConfig, autocast_dynamics
from online_gpis.gpis.kernels import aug_query, aug_train

Mode = Literal["nominal", "local", "recovery"]
MODES: tuple[str, ...] = ("nominal", "local", "recovery")


@dataclass(frozen=True)
class TAMPCConfig:
    """TAMPC parameters; defaults are the peg's (docs/tampc.md).

    Per-task values are set by each task's ``default_config`` (the task registry): ``speed_window``
    15 for Peg-U (5 otherwise), ``trap_weight_decay`` 0.95 for Peg-I (0.9 otherwise), ``goal_q``
    sized to the state.
    """

    # --- mode switching
    #: local mode when ||(X_t - f(X_t-1, u_t-1)) / E|| exceeds this
    error_threshold: float = 12.3
    #: E per state dimension (state units) where the dynamics exposes no ``mean_abs_error``
    default_error_scale: float = 1e-3
    #: ||u|| at or below this is a zero-effort step: it neither triggers local mode nor counts
    #: as recognised (controls are in [-1, 1]^nu)
    min_effort: float = 0.1
    #: consecutive recognised steps that end local mode
    leave_local_steps: int = 3
    # --- online GP on f's error (local and recovery modes)
    #: False: no online error model (the rope); local mode then plans with f alone, M = 1
    use_gp: bool = True
    gp_window: int = 50
    gp_steps: int = 15
    gp_lr: float = 0.1
    #: floor of the per-dimension input standardisation scale (inputs are (X, u))
    gp_input_floor: float = 1e-3
    #: M: rollouts per control sequence while the GP is used
    rollout_samples: int = 10
    # --- trap detection
    #: v_nom and the stuck test use average planar speeds over windows of this many steps
    speed_window: int = 5
    stuck_factor: float = 0.6
    #: state indices of the planar position used for speeds and distances
    distance_idx: tuple[int, ...] = (0, 1)
    # --- trap cost
    trap_weight_init: float = 1.0
    #: per nominal step
    trap_weight_decay: float = 0.9
    #: cap of 1/d^2 (1/m^2)
    trap_cost_cap: float = 1e5
    #: "exact": w = goal / unit trap cost at the last nominal states on leaving recovery;
    #: "original": that divided once more by the old w (the original code's quirk, kept by
    #: default: see docs/tampc.md)
    trap_renorm: Literal["exact", "original"] = "original"
    #: where the trap cost's distance d is measured: "pre" (ours, the default so far: from the
    #: state the action is applied at) or "post" (the setup's: from the predicted state after it)
    trap_distance: Literal["pre", "post"] = "pre"
    # --- recovery
    recovery_horizon: int = 5
    #: recognised steps that end recovery
    recovery_exit_steps: int = 3
    recovery_max_steps: int = 20
    #: "slow" for the moved-away exit: recent average speed below this times v_nom
    recovery_slow_factor: float = 0.1
    #: cost (a): the last this many nominal states; cost (b): this many largest-move states
    n_nominal_targets: int = 5
    n_free_targets: int = 4
    #: also charge the trap cost in recovery (not part of TAMPC's recovery costs; off by default)
    recovery_trap_cost: bool = False
    #: "none": the recovery costs as they are (squared distances, ~1e-3 m^2, near MPPI's lambda);
    #: "step": each divided by (recovery_horizon + terminal_weight) v_nom^2, so that a plan one
    #: nominal step nearer its targets at every step costs ~1 less (an option of ours, docs/tampc.md)
    recovery_cost_scale: Literal["none", "step"] = "none"
    # --- bandit over the blend of the two recovery costs
    bandit_arms: int = 100
    thompson_every: int = 3
    bandit_obs_noise: float = 0.3
    bandit_process_noise: float = 0.1
    # --- goal cost (X - g)^T Q (X - g) + u^T R u, terminal weight x the state part
    goal_q: tuple[float, ...] = (1.0, 1.0, 0.0, 0.0, 0.0)
    control_r: float = 0.01
    terminal_weight: float = 50.0
    #: the terminal term weights the whole last-step goal cost, u^T R u included (the setup's);
    #: False: the state part only (ours, the default so far)
    terminal_control: bool = False

    def __post_init__(self) -> None:
        check(self.error_threshold > 0, f"error_threshold must be > 0, got {self.error_threshold}")
        check(self.default_error_scale > 0, "default_error_scale must be > 0")
        check(self.min_effort >= 0, f"min_effort must be >= 0, got {self.min_effort}")
        for name in ("leave_local_steps", "gp_window", "rollout_samples", "speed_window",
                     "recovery_horizon", "recovery_exit_steps", "recovery_max_steps",
                     "n_nominal_targets", "n_free_targets", "thompson_every"):
            check(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        check(self.gp_steps >= 0, f"gp_steps must be >= 0, got {self.gp_steps}")
        check(self.gp_lr > 0, f"gp_lr must be > 0, got {self.gp_lr}")
        check(self.gp_input_floor > 0, "gp_input_floor must be > 0")
        check(0 < self.stuck_factor < 1, f"stuck_factor must be in (0, 1), got {self.stuck_factor}")
        check(len(self.distance_idx) >= 1, "distance_idx needs at least one state index")
        check(all(i >= 0 for i in self.distance_idx), f"distance_idx must be >= 0: {self.distance_idx}")
        check(len(set(self.distance_idx)) == len(self.distance_idx), "distance_idx has repeats")
        check(self.trap_weight_init > 0, "trap_weight_init must be > 0")
        check(0 < self.trap_weight_decay <= 1, "trap_weight_decay must be in (0, 1]")
        check(self.trap_cost_cap > 0, f"trap_cost_cap must be > 0, got {self.trap_cost_cap}")
        check(self.trap_renorm in ("exact", "original"), f"trap_renorm: {self.trap_renorm!r}")
        check(self.trap_distance in ("pre", "post"), f"trap_distance: {self.trap_distance!r}")
        check(
            self.recovery_cost_scale in ("none", "step"),
            f"recovery_cost_scale must be 'none' or 'step': {self.recovery_cost_scale!r}",
        )
        check(0 <= self.recovery_slow_factor < 1, "recovery_slow_factor must be in [0, 1)")
        check(self.bandit_arms >= 2, f"bandit_arms must be >= 2, got {self.bandit_arms}")
        check(self.bandit_obs_noise > 0, "bandit_obs_noise must be > 0")
        check(self.bandit_process_noise >= 0, "bandit_process_noise must be >= 0")
        check(len(self.goal_q) >= 1 and all(q >= 0 for q in self.goal_q), "goal_q must be >= 0")
        check(self.control_r >= 0, f"control_r must be >= 0, got {self.control_r}")
        check(self.terminal_weight >= 0, f"terminal_weight must be >= 0: {self.terminal_weight}")


# ----------------------------------------------------------------------------- pure pieces


def goal_cost(
    states: torch.Tensor,
    actions: torch.Tensor,
    goal: torch.Tensor,
    q: torch.Tensor,
    r: float,
    terminal_weight: float,
    terminal_control: bool = False,
) -> torch.Tensor:
    """Quadratic goal cost of rollouts.

    ``sum_t [(X_t - g)^T Q (X_t - g) + r |u_t|^2] + w_T (X_T - g)^T Q (X_T - g)``, and with
    ``terminal_control`` also ``+ w_T r |u_T|^2`` (the terminal term is then w_T x the last step's
    whole running cost).

    Args:
        states: (..., T, nx) states after each action; actions: (..., T, nu).
        goal: (nx,); q: (nx,) diagonal of Q; r: control weight; terminal_weight: w_T.

    Returns:
        (...,) cost.
    """
    e2 = (states - goal) ** 2 * q  # (..., T, nx)
    u2 = r * (actions**2).sum(-1)  # (..., T)
    running = e2.sum(-1) + u2
    last = running[..., -1] if terminal_control else e2[..., -1, :].sum(-1)
    return running.sum(-1) + terminal_weight * last


def trap_unit_cost(
    states: torch.Tensor,
    actions: torch.Tensor,
    trap_states: torch.Tensor,
    trap_actions: torch.Tensor,
    idx: torch.Tensor,
    cap: float,
) -> torch.Tensor:
    """Trap cost with unit weight: ``sum_traps min(1/d^2, cap) max(cos(u, u_trap), 0)``.

    Args:
        states: (..., nx) states where ``actions`` (..., nu) are applied.
        trap_states: (n, nx); trap_actions: (n, nu); n may be 0.
        idx: (p,) long, the planar state indices of d; cap: the 1/d^2 cap (1/m^2).

    Returns:
        (...,) cost, >= 0; zero for an action at an angle of 90 degrees or more to every trap
        action.
    """
    if trap_states.shape[0] == 0:
        return states.new_zeros(states.shape[:-1])
    diff = states[..., None, :].index_select(-1, idx) - trap_states.index_select(-1, idx)
    d2 = (diff**2).sum(-1)  # (..., n)
    inv = 1.0 / d2.clamp_min(1.0 / cap)  # min(1/d^2, cap)
    dot = (actions[..., None, :] * trap_actions).sum(-1)  # (..., n)
    norm = actions.norm(dim=-1, keepdim=True) * trap_actions.norm(dim=-1)  # (..., n)
    cos = dot / norm.clamp_min(1e-12)
    return (inv * cos.clamp_min(0.0)).sum(-1)


def window_speeds(positions: torch.Tensor, window: int) -> torch.Tensor:
    """Average speeds over sliding windows: ``|p[i + w] - p[i]| / w``.

    Args:
        positions: (N, p) consecutive planar positions (m); window: w steps.

    Returns:
        (max(N - w, 0),) speeds (m per step).
    """
    if positions.shape[0] <= window:
        return positions.new_zeros(0)
    return (positions[window:] - positions[:-window]).norm(dim=-1) / window


def is_stuck(positions: torch.Tensor, window: int, v_nom: float, factor: float) -> bool:
    """TAMPC's stuck test on the positions (N, p) since local-mode start.

    True when at least one full window exists and the slowest window's average speed is below
    ``factor * v_nom`` (never with ``v_nom <= 0``, i.e. before any nominal motion was seen).
    """
    speeds = window_speeds(positions, window)
    if speeds.numel() == 0 or v_nom <= 0:
        return False
    return bool(speeds.min() < factor * v_nom)


def select_trap(
    states: torch.Tensor,
    next_states: torch.Tensor,
    predicted: torch.Tensor,
    idx: torch.Tensor,
) -> int | None:
    """The transition whose actual / predicted planar displacement ratio is smallest, if < 1.

    Args:
        states, next_states, predicted: (N, nx) ``X_t``, ``X_t+1`` and ``f(X_t, u_t)``.
        idx: (p,) planar state indices.

    Returns:
        The index in [0, N), or None (no transitions, no predicted motion, or no ratio < 1).
    """
    if states.shape[0] == 0:
        return None
    actual = (next_states - states).index_select(-1, idx).norm(dim=-1)  # (N,)
    pred = (predicted - states).index_select(-1, idx).norm(dim=-1)  # (N,)
    ratio = torch.where(pred > 1e-9, actual / pred.clamp_min(1e-9), torch.inf)
    i = int(torch.argmin(ratio))
    return i if bool(ratio[i] < 1.0) else None


# ----------------------------------------------------------------------------- online error GP


# Above this squared norm (in lengthscale units) the matmul form of the squared distance loses
# more than ~1e-10 of the exponent to cancellation (2.2e-16 x |z|^2), so distances are taken from
# explicit differences instead. Fits drive a lengthscale to ~1e-6 when the robot stalls, giving
# |z| ~ 1e6, and then the matmul form makes the Gram matrix indefinite.
_MM_SAFE_SQNORM = 1e6


def rbf_unit(za: torch.Tensor, zb: torch.Tensor) -> torch.Tensor:
    """exp(-|a - b|^2 / 2) for inputs already divided by their lengthscales.

    Args:
        za: (..., A, d); zb: (..., B, d).

    Returns:
        (..., A, B). One batched matmul of augmented vectors when the inputs are small enough for
        its cancellation error to be negligible, explicit differences otherwise.
    """
    a, b = aug_query(za, 1.0), aug_train(zb, 1.0)  # (..., A, d + 2), (..., B, d + 2)
    d = za.shape[-1]
    if max(float(a[..., d].max()), float(b[..., d + 1].max())) > _MM_SAFE_SQNORM:
        d2 = torch.cdist(za, zb, compute_mode="donot_use_mm_for_euclid_dist").square_()
    else:
        d2 = torch.matmul(a, b.transpose(-1, -2)).clamp_min_(0.0)
    return d2.mul_(-0.5).exp_()


class _BatchRBFGP(gpytorch.models.ExactGP):
    """Independent RBF GPs, one per output dimension, as a gpytorch batch of size nx."""

    def __init__(
        self, x: torch.Tensor, y: torch.Tensor, likelihood: gpytorch.likelihoods.Likelihood
    ) -> None:
        super().__init__(x, y, likelihood)
        batch = torch.Size([x.shape[0]])
        self.mean_module = gpytorch.means.ConstantMean(batch_shape=batch)
        self.covar_module = gpytorch.kernels.ScaleKernel(
            gpytorch.kernels.RBFKernel(ard_num_dims=x.shape[-1], batch_shape=batch),
            batch_shape=batch,
        )

    #: build the training covariance from explicit differences (set by ResidualGP.fit for a
    #: step whose MLL failed on gpytorch's form)
    explicit_distances: bool = False

    def forward(self, x: torch.Tensor) -> gpytorch.distributions.MultivariateNormal:
        """The training prior at x (nx, N, d): gpytorch's RBF, or one from explicit differences.

        gpytorch forms squared distances as |a|^2 + |b|^2 - 2 a.b. When a fit drives a lengthscale
        to ~1e-6 (a stalled robot: the window's states all but equal), the scaled inputs reach
        |z|^2 ~ 1e13, that form's rounding (~1e-4 in k) can make K + noise I indefinite, and the
        MLL's Cholesky fails (seen on Peg-T under ``trap_renorm="exact"``). With
        ``explicit_distances`` the covariance is built from explicit differences, as
        :func:`rbf_unit` does at query time.
        """
        mean = self.mean_module(x)
        kern = self.covar_module
        if not self.explicit_distances:
            return gpytorch.distributions.MultivariateNormal(mean, kern(x))
        z = x / kern.base_kernel.lengthscale  # (nx, N, d)
        d2 = (z.unsqueeze(-2) - z.unsqueeze(-3)).square().sum(-1)  # (nx, N, N)
        covar = kern.outputscale[:, None, None] * d2.mul(-0.5).exp()
        return gpytorch.distributions.MultivariateNormal(mean, covar)


class ResidualGP:
    """Online GP on the nominal model's one-step error ``X_next - f(X, u)``.

    Inputs are (X, u) standardised over the window (scale floored at ``input_floor``); targets
    are standardised per dimension with the scale floored at ``target_floor`` (E, so a
    dimension f predicts exactly gets samples of order E, not of order 1). Hyperparameters are
    kept from fit to fit (warm start). Computations are in float64.

    Args:
        nx, nu: state and control sizes.
        window: keep the latest this many transitions.
        steps, lr: Adam steps and learning rate per :meth:`fit`.
        target_floor: (nx,) minimum target scale (state units).
        input_floor: minimum input scale.
    """

    def __init__(
        self,
        nx: int,
        nu: int,
        window: int,
        steps: int,
        lr: float,
        target_floor: torch.Tensor,
        input_floor: float,
        device: torch.device | str = "cpu",
    ) -> None:
        self.nx, self.nu = nx, nu
        self.steps, self.lr = steps, lr
        self.device = torch.device(device)
        self.dtype = torch.float64
        self.target_floor = torch.as_tensor(target_floor, dtype=self.dtype, device=self.device)
        if self.target_floor.shape != (nx,):
            raise ValueError(f"target_floor must be ({nx},), got {tuple(self.target_floor.shape)}")
        self.input_floor = input_floor
        self._data: deque[torch.Tensor] = deque(maxlen=window)
        self.model: _BatchRBFGP | None = None
        self.likelihood: gpytorch.likelihoods.GaussianLikelihood | None = None
        self._opt: torch.optim.Optimizer | None = None
        #: Adam steps whose MLL needed the explicit-difference covariance (gpytorch's failed)
        self.explicit_steps = 0

    def __len__(self) -> int:
        return len(self._data)

    def clear(self) -> None:
        """Drop the data and the fitted model."""
        self._data.clear()
        self.model = self.likelihood = self._opt = None

    def add(self, state: torch.Tensor, action: torch.Tensor, residual: torch.Tensor) -> None:
        """Append one transition: state (nx,), action (nu,), residual X_next - f(X, u) (nx,)."""
        if state.shape != (self.nx,) or action.shape != (self.nu,) or residual.shape != (self.nx,):
            raise ValueError(
                f"expected ({self.nx},), ({self.nu},), ({self.nx},); got {tuple(state.shape)}, "
                f"{tuple(action.shape)}, {tuple(residual.shape)}"
            )
        row = torch.cat([state, action, residual]).to(self.device, self.dtype)
        self._data.append(row)

    def fit(self) -> None:
        """Refresh the standardisation and train data; run ``steps`` Adam steps on the MLL."""
        if len(self._data) == 0:
            return
        data = torch.stack(list(self._data))  # (N, nx + nu + nx)
        d_in = self.nx + self.nu
        z, y = data[:, :d_in], data[:, d_in:]  # (N, nx + nu), (N, nx)
        self.in_mean = z.mean(0)
        self.in_scale = z.std(0, correction=0).clamp_min(self.input_floor)
        self.out_mean = y.mean(0)
        self.out_scale = y.std(0, correction=0).clamp_min(0.0).maximum(self.target_floor)
        zn = ((z - self.in_mean) / self.in_scale).expand(self.nx, -1, -1)  # (nx, N, d_in)
        yn = ((y - self.out_mean) / self.out_scale).T.contiguous()  # (nx, N)
        if self.model is None:
            self.likelihood = gpytorch.likelihoods.GaussianLikelihood(
                batch_shape=torch.Size([self.nx])
            ).to(self.device, self.dtype)
            self.model = _BatchRBFGP(zn, yn, self.likelihood).to(self.device, self.dtype)
            self._opt = torch.optim.Adam(self.model.parameters(), lr=self.lr)
        else:
            self.model.set_train_data(zn, yn, strict=False)
        self.model.train()
        self.likelihood.train()
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(self.likelihood, self.model)
        with torch.enable_grad():
            for _ in range(self.steps):
                self._opt.zero_grad()
                try:
                    loss = -mll(self.model(zn), yn).sum()
                except NotPSDError:
                    # gpytorch's distance form past its cancellation limit (see _BatchRBFGP):
                    # this step's loss from explicit differences instead. Only here, so that
                    # every fit gpytorch's form gets through is unchanged (the recorded trials).
                    self.explicit_steps += 1
                    self.model.explicit_distances = True
                    try:
                        loss = -mll(self.model(zn), yn).sum()
                    finally:
                        self.model.explicit_distances = False
                loss.backward()
                self._opt.step()
        self.model.eval()
        self.likelihood.eval()
        with torch.no_grad():
            self._cache(zn[0], yn)

    def _cache(self, zn: torch.Tensor, yn: torch.Tensor) -> None:
        """Factor the fitted GPs once per fit: K = os k(Z, Z) + noise I = L L^T, alpha = K^-1 (y - c)."""
        kern = self.model.covar_module
        self._ls = kern.base_kernel.lengthscale.detach()  # (nx, 1, d_in)
        self._os = kern.outputscale.detach()  # (nx,)
        self._noise = self.likelihood.noise.detach().reshape(self.nx)  # (nx,)
        self._const = self.model.mean_module.constant.detach().reshape(self.nx)  # (nx,)
        self._zs = zn / self._ls  # (nx, N, d_in)
        kzz = self._os[:, None, None] * rbf_unit(self._zs, self._zs)
        kzz = kzz + self._noise[:, None, None] * torch.eye(zn.shape[-2], dtype=self.dtype, device=self.device)
        # with the jitter retries of gpytorch's own training path, as a last resort
        self._chol = psd_safe_cholesky(kzz)  # (nx, N, N)
        self._alpha = torch.cholesky_solve((yn - self._const[:, None]).unsqueeze(-1), self._chol)
        # Query-time L^-T: v^T = k_xZ L^-T is then one batched matmul per rollout step (a trsm on
        # (nx, N, B) costs more on CPU).
        eye = torch.eye(zn.shape[-2], dtype=self.dtype, device=self.device).expand_as(self._chol)
        linv_t = torch.linalg.solve_triangular(self._chol, eye, upper=False).transpose(-1, -2)
        # the output scale is folded in here, so queries need only exp(-d2 / 2)
        self._linv_t = (self._os[:, None, None] * linv_t).contiguous()  # (nx, N, N)
        self._alpha_os = self._os[:, None, None] * self._alpha  # (nx, N, 1)

    @torch.no_grad()
    def predict(self, state: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Predictive mean and variance (noise included) of the error, in standardised units.

        Args:
            state: (B, nx); action: (B, nu).

        Returns:
            mean (nx, B) and variance (nx, B) of the standardised targets; the same as
            ``likelihood(model(inputs))`` of gpytorch, from the factor cached at :meth:`fit`.
        """
        if self.model is None:
            raise RuntimeError("predict before fit")
        z = torch.cat([state, action], dim=-1).to(self.device, self.dtype)  # (B, nx + nu)
        zs = ((z - self.in_mean) / self.in_scale) / self._ls  # (nx, B, d_in)
        kxz = rbf_unit(zs, self._zs)  # (nx, B, N), without the output scale (folded into the cache)
        mean = self._const[:, None] + torch.bmm(kxz, self._alpha_os).squeeze(-1)  # (nx, B)
        v2 = torch.bmm(kxz, self._linv_t).square_()  # (nx, B, N): (k_xZ L^-T)^2
        var = self._os[:, None] + self._noise[:, None] - v2.sum(-1)  # (nx, B)
        return mean, var.clamp_min(0.0)

    @torch.no_grad()
    def sample(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Sample the error at a batch: state (B, nx), action (B, nu) -> (B, nx), state's dtype.

        Each entry is an independent draw from the GP's predictive (noise included); zeros
        before the first :meth:`fit`.
        """
        if self.model is None:
            return torch.zeros_like(state)
        mean, var = self.predict(state, action)  # (nx, B) each
        draw = mean + var.sqrt() * torch.randn_like(mean)  # (nx, B)
        return (draw.T * self.out_scale + self.out_mean).to(state)  # (B, nx)

    @property
    def lengthscale(self) -> torch.Tensor | None:
        """(nx, 1, nx + nu) ARD lengthscales in standardised units, None before a fit."""
        if self.model is None:
            return None
        return self.model.covar_module.base_kernel.lengthscale.detach()


# ----------------------------------------------------------------------------- controller


class TAMPC(Controller):
    """TAMPC on pytorch_mppi (nominal / local / recovery modes; see the module docstring).

    Args:
        dynamics: nominal f: (B, nx), (B, nu) -> (B, nx), batched, in MPPI's dtype.
        goal: (nx,) goal state (only the entries Q weights matter).
        error_scale: (nx,) E, f's mean absolute one-step error per state dimension (> 0).
        nx: state size.
        mppi_cfg: K, T, lambda, noise and bounds (recovery uses ``recovery_horizon``).
        cfg: TAMPC parameters.
        seed: seeds the bandit's Thompson draws.
        device: torch device of the MPPI rollouts.
    """

    def __init__(
        self,
        dynamics: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        goal: torch.Tensor,
        error_scale: torch.Tensor,
        nx: int,
        mppi_cfg: MPPIConfig | None = None,
        cfg: TAMPCConfig | None = None,
        seed: int = 0,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__()
        self.cfg = cfg or TAMPCConfig()
        self.mppi_cfg = mppi_cfg or MPPIConfig()
        self.device = torch.device(device)
        self.dtype = self.mppi_cfg.torch_dtype
        self.nx, self.nu = nx, self.mppi_cfg.nu
        c = self.cfg
        kw = dict(device=self.device, dtype=self.dtype)
        if len(c.goal_q) != nx:
            raise ValueError(f"goal_q has {len(c.goal_q)} entries for a {nx}-d state")
        if max(c.distance_idx) >= nx:
            raise ValueError(f"distance_idx {c.distance_idx} out of range for a {nx}-d state")
        self.goal = torch.as_tensor(goal, **kw).reshape(-1)
        if self.goal.shape != (nx,) or not torch.isfinite(self.goal).all():
            raise ValueError(f"goal must be ({nx},) and finite, got {goal!r}")
        self.error_scale = torch.as_tensor(error_scale, **kw).reshape(-1)
        if self.error_scale.shape != (nx,) or not bool((self.error_scale > 0).all()):
            raise ValueError(f"error_scale must be ({nx},) and > 0, got {error_scale!r}")
        self.f = dynamics
        self.q = torch.tensor(c.goal_q, **kw)
        self.idx = torch.tensor(c.distance_idx, dtype=torch.long, device=self.device)
        self.gp = ResidualGP(
            nx, self.nu, c.gp_window, c.gp_steps, c.gp_lr, self.error_scale, c.gp_input_floor,
            self.device,
        )
        gen = torch.Generator().manual_seed(seed)
        self.bandit = KalmanBandit(
            convex_arms(c.bandit_arms), c.bandit_obs_noise, c.bandit_process_noise, generator=gen
        )
        m_local = c.rollout_samples if c.use_gp else 1
        self.mppi: dict[str, MPPI] = {
            "nominal": self._make_mppi(self._nominal_dynamics, self._goal_trap_cost,
                                       self.mppi_cfg.horizon, 1),
            "local": self._make_mppi(self._local_dynamics, self._goal_trap_cost,
                                     self.mppi_cfg.horizon, m_local),
            "recovery": self._make_mppi(self._local_dynamics, self.recovery_cost,
                                        c.recovery_horizon, m_local),
        }
        self._x0 = torch.zeros(nx, **kw)
        self._init_episode()

    def _make_mppi(
        self,
        dynamics: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        cost: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        horizon: int,
        m: int,
    ) -> MPPI:
        mc = self.mppi_cfg
        kw = dict(device=self.device, dtype=self.dtype)
        return MPPI(
            autocast_dynamics(dynamics, mc.rollout_autocast, self.device),
            lambda s, u: torch.zeros(s.shape[0], **kw),
            self.nx,
            torch.diag(torch.tensor(mc.noise_sigma, **kw)),
            num_samples=mc.samples,
            horizon=horizon,
            device=self.device,
            terminal_state_cost=cost,
            lambda_=mc.lambda_,
            u_min=torch.tensor(mc.u_min, **kw),
            u_max=torch.tensor(mc.u_max, **kw),
            rollout_samples=m,
        )

    def _init_episode(self) -> None:
        c = self.cfg
        kw = dict(device=self.device, dtype=self.dtype)
        self.mode: Mode = "nominal"
        self.trap_weight = c.trap_weight_init
        self.trap_states = torch.zeros(0, self.nx, **kw)
        self.trap_actions = torch.zeros(0, self.nu, **kw)
        self.v_nom = 0.0
        self._v_full = 0.0  # best full-window nominal speed
        self._v_partial = 0.0  # best speed of a short nominal run, until a full window exists
        self._nominal_run: list[torch.Tensor] = []  # planar positions of the current nominal run
        #: (state, action, next state) of the last nominal steps
        self._nominal_sa: deque[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = deque(
            maxlen=c.n_nominal_targets
        )
        # transitions since local-mode start: X_t, u_t, X_t+1, f(X_t, u_t)
        self._local_tr: list[tuple[torch.Tensor, ...]] = []
        self._local_pos: list[torch.Tensor] = []
        self._recognised = 0
        self._rec_steps = 0
        self._rec_pos: list[torch.Tensor] = []
        self._arm = 0
        self._pull_start: torch.Tensor | None = None
        self._pull_steps = 0
        self._targets_a = torch.zeros(0, self.nx, **kw)
        self._targets_b = torch.zeros(0, self.nx, **kw)
        self.n_recoveries = 0
        self.last_terms: dict[str, float] = {}
        self._terms_batch: dict[str, torch.Tensor] = {}
        self.gp.clear()
        self.bandit.reset()

    # ------------------------------------------------------------------ MPPI callbacks

    def _nominal_dynamics(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return self.f(x, u)

    def _local_dynamics(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """f + a GP error sample: (MK, nx), (MK, nu) -> (MK, nx)."""
        nxt = self.f(x, u)
        if self.cfg.use_gp:
            nxt = nxt + self.gp.sample(x, u)
        return nxt

    def _prev_states(self, states: torch.Tensor, start: torch.Tensor | None = None) -> torch.Tensor:
        """(M, K, T, nx) states after each action -> (M, K, T, nx) states each action starts from."""
        m, k, _, nx = states.shape
        x0 = (self._x0 if start is None else start).to(states).expand(m, k, 1, nx)
        return torch.cat([x0, states[:, :, :-1]], dim=2)

    def trap_cost(
        self, states: torch.Tensor, actions: torch.Tensor, start: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The trap cost MPPI sees: states (M, K, T, nx) after each action, actions (M, K, T, nu)
        -> (M, K), the trap weight w x the unit trap cost summed over T. d is measured from the
        state each action starts from (trap_distance "pre": ``start`` (nx,), by default the state
        of the last :meth:`command`, then the rollout's states) or the state it reaches ("post")."""
        at = states if self.cfg.trap_distance == "post" else self._prev_states(states, start)
        unit = trap_unit_cost(
            at, actions, self.trap_states, self.trap_actions, self.idx, self.cfg.trap_cost_cap
        )  # (M, K, T)
        return self.trap_weight * unit.sum(-1)

    def _goal_trap_cost(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """states (M, K, T, nx), actions (M, K, T, nu) -> (M, K): goal + trap cost."""
        c = self.cfg
        j_g = goal_cost(
            states, actions, self.goal, self.q, c.control_r, c.terminal_weight, c.terminal_control
        )
        j_t = self.trap_cost(states, actions)
        self._terms_batch = {"goal": j_g, "trap": j_t}
        return j_g + j_t

    @property
    def recovery_targets(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The recovery costs' targets, set on entering recovery: (a) the last nominal states
        (n_a, nx) and (b) the largest-move states (n_b, nx)."""
        return self._targets_a, self._targets_b

    def recovery_cost(
        self, states: torch.Tensor, actions: torch.Tensor, arm: int | None = None
    ) -> torch.Tensor:
        """The recovery cost MPPI sees: states (M, K, T, nx), actions (M, K, T, nu) -> (M, K), the
        blend of the bandit's arm (by default the arm drawn for this recovery) of two goal costs
        with the goal cost's structure (running + terminal weight x last step, + u^T R u):
        (a) squared planar distance to the nearest of the last nominal states and
        (b) the same to the nearest of the largest-move states (:attr:`recovery_targets`)."""
        pos = states.index_select(-1, self.idx)  # (M, K, T, p)
        w = self.bandit.arms[self._arm if arm is None else arm]
        total = self.cfg.control_r * (actions**2).sum(-1).sum(-1)  # (M, K)
        terms: dict[str, torch.Tensor] = {}
        for name, targets, wi in (("rec_a", self._targets_a, w[0]), ("rec_b", self._targets_b, w[1])):
            if targets.shape[0] == 0 or float(wi) == 0.0:
                continue
            tp = targets.index_select(-1, self.idx)  # (n, p)
            d2 = ((pos[..., None, :] - tp) ** 2).sum(-1).amin(-1)  # (M, K, T)
            j = d2.sum(-1) + self.cfg.terminal_weight * d2[..., -1]  # (M, K)
            if self.cfg.recovery_cost_scale == "step":
                j = j / self._rec_scale
            terms[name] = j
            total = total + float(wi) * j
        if self.cfg.recovery_trap_cost:
            j_t = self.trap_cost(states, actions)
            terms["trap"] = j_t
            total = total + j_t
        self._terms_batch = terms
        return total

    # ------------------------------------------------------------------ mode logic

    def _planar(self, x: torch.Tensor) -> torch.Tensor:
        return x.index_select(-1, self.idx)

    def _set_mode(self, mode: Mode) -> None:
        """Switch modes; nominal <-> local hand over the plan, recovery and after start fresh."""
        old = self.mode
        if mode == old:
            return
        if {old, mode} == {"nominal", "local"}:
            self.mppi[mode].U = self.mppi[old].U.clone()
        else:
            self.mppi[mode].reset()
        self.mode = mode

    def _update_v_nom(self, x: torch.Tensor, x_next: torch.Tensor) -> None:
        if not self._nominal_run:
            self._nominal_run.append(self._planar(x))
        self._nominal_run.append(self._planar(x_next))
        w = self.cfg.speed_window
        run = self._nominal_run
        if len(run) > w:
            v = float((run[-1] - run[-1 - w]).norm()) / w
            self._v_full = max(self._v_full, v)
            del run[: len(run) - w - 1]  # only the last window is ever needed
        elif len(run) >= 3:
            # no full window yet (short approaches, Peg-U's 15): the whole run so far
            v = float((run[-1] - run[0]).norm()) / (len(run) - 1)
            self._v_partial = max(self._v_partial, v)
        self.v_nom = self._v_full if self._v_full > 0 else self._v_partial

    def _enter_local(self, transition: tuple[torch.Tensor, ...]) -> None:
        self._set_mode("local")
        self._local_tr = [transition]
        self._local_pos = [self._planar(transition[2])]
        self._recognised = 0
        self._nominal_run = []

    def _enter_recovery(self, x_next: torch.Tensor) -> None:
        c = self.cfg
        xs, us, xn, pred = (torch.stack(t) for t in zip(*self._local_tr, strict=True))
        i = select_trap(xs, xn, pred, self.idx)
        if i is not None:
            self.trap_states = torch.cat([self.trap_states, xs[i : i + 1]])
            self.trap_actions = torch.cat([self.trap_actions, us[i : i + 1]])
        if self._nominal_sa:
            self._targets_a = torch.stack([s for s, _, _ in self._nominal_sa])
        else:
            self._targets_a = xs[:1]
        moved = (xn - xs).index_select(-1, self.idx).norm(dim=-1)  # (N,)
        top = torch.topk(moved, min(c.n_free_targets, moved.shape[0])).indices
        self._targets_b = xs[top]
        # recovery_cost_scale "step": one nominal step's squared length over the whole horizon
        self._rec_scale = (c.recovery_horizon + c.terminal_weight) * max(self.v_nom, 1e-6) ** 2
        self._set_mode("recovery")
        self.n_recoveries += 1
        self._recognised = 0
        self._rec_steps = 0
        self._rec_pos = [self._planar(x_next)]
        self._arm = self.bandit.sample()
        self._pull_start = self._planar(x_next)
        self._pull_steps = 0

    def _reward_pull(self, x_next: torch.Tensor) -> None:
        """Bandit reward of the current arm: average planar speed since the pull / v_nom."""
        if self._pull_steps == 0 or self._pull_start is None:
            return
        speed = float((self._planar(x_next) - self._pull_start).norm()) / self._pull_steps
        self.bandit.update(self._arm, speed / max(self.v_nom, 1e-12))

    def _leave_recovery(self) -> None:
        self._renormalise_trap_weight()
        self._set_mode("nominal")
        self._local_tr, self._local_pos = [], []
        self._recognised = 0
        self._nominal_run = []

    def _renormalise_trap_weight(self) -> None:
        """w so that trap cost matches goal cost at the last nominal states (see docs/tampc.md)."""
        if self.trap_states.shape[0] == 0 or not self._nominal_sa:
            return
        c = self.cfg
        s = torch.stack([s for s, _, _ in self._nominal_sa])  # (n, nx)
        a = torch.stack([a for _, a, _ in self._nominal_sa])  # (n, nu)
        at = torch.stack([xn for _, _, xn in self._nominal_sa]) if c.trap_distance == "post" else s
        j_g = ((s - self.goal) ** 2 * self.q).sum(-1) + c.control_r * (a**2).sum(-1)  # (n,)
        unit = trap_unit_cost(at, a, self.trap_states, self.trap_actions, self.idx, c.trap_cost_cap)
        g, t = float(j_g.mean()), float(unit.mean())
        if t <= 1e-12 or g <= 0:
            return  # nominal actions never pointed at a trap: nothing to compare with
        w = g / t
        if c.trap_renorm == "original":
            w = w / self.trap_weight
        self.trap_weight = w

    # ------------------------------------------------------------------ contract

    def reset(self, state: torch.Tensor) -> None:
        state = self.check_state(state, self.nx)
        for m in self.mppi.values():
            m.reset()
        self._init_episode()
        self._x0 = state.to(self.device, self.dtype)

    def prediction_error(
        self, state: torch.Tensor, action: torch.Tensor, next_state: torch.Tensor
    ) -> tuple[float, torch.Tensor]:
        """Normalised one-step error ``||(X_t+1 - f(X_t, u_t)) / E||`` and f(X_t, u_t) (nx,)."""
        with torch.no_grad():
            pred = self.f(state.unsqueeze(0), action.unsqueeze(0))[0]
        return float(((next_state - pred) / self.error_scale).norm()), pred

    def observe(
        self, state: torch.Tensor, action: torch.Tensor, next_state: torch.Tensor, frame: Any = None
    ) -> None:
        c = self.cfg
        t0 = time.perf_counter()
        kw = dict(device=self.device, dtype=self.dtype)
        x = self.check_state(state, self.nx).to(**kw)
        u = self.check_state(action, self.nu, "action").to(**kw)
        xn = self.check_state(next_state, self.nx, "next_state").to(**kw)
        err, pred = self.prediction_error(x, u, xn)
        effort = float(u.norm()) > c.min_effort
        high = effort and err > c.error_threshold
        recognised = effort and not high
        tr = (x, u, xn, pred)
        self.gp.add(x, u, xn - pred)
        mode = self.mode  # the mode this step was taken in
        if mode == "nominal":
            self._nominal_sa.append((x, u, xn))
            self.trap_weight *= c.trap_weight_decay
            self._update_v_nom(x, xn)
            if high:
                self._enter_local(tr)
        elif mode == "local":
            self._local_tr.append(tr)
            self._local_pos.append(self._planar(xn))
            self._recognised = self._recognised + 1 if recognised else (0 if high else self._recognised)
            if self._recognised >= c.leave_local_steps:
                self._set_mode("nominal")
                self._nominal_run = []
            elif is_stuck(torch.stack(self._local_pos), c.speed_window, self.v_nom, c.stuck_factor):
                self._enter_recovery(xn)
        else:
            self._local_tr.append(tr)
            self._rec_steps += 1
            self._rec_pos.append(self._planar(xn))
            self._pull_steps += 1
            self._recognised = self._recognised + 1 if recognised else (0 if high else self._recognised)
            recent = self._rec_pos[-(c.speed_window + 1):]
            recent_speed = float((recent[-1] - recent[0]).norm()) / (len(recent) - 1)
            moved = float((self._rec_pos[-1] - self._rec_pos[0]).norm())
            done = (
                self._recognised >= c.recovery_exit_steps
                or (moved > self.v_nom and recent_speed < c.recovery_slow_factor * self.v_nom)
                or self._rec_steps >= c.recovery_max_steps
            )
            if done:
                self._reward_pull(xn)
                self._leave_recovery()
            elif self._pull_steps >= c.thompson_every:
                self._reward_pull(xn)
                self._arm = self.bandit.sample()
                self._pull_start, self._pull_steps = self._planar(xn), 0
        t1 = time.perf_counter()
        if c.use_gp and self.mode != "nominal":
            self.gp.fit()
        t2 = time.perf_counter()
        self.diagnostics.update(
            pred_error=err,
            recognised=self._recognised,
            v_nom=self.v_nom,
            observe_s=t1 - t0,
            gp_fit_s=t2 - t1 if self.mode != "nominal" else 0.0,
        )

    def command(self, state: torch.Tensor) -> torch.Tensor:
        state = self.check_state(state, self.nx)
        t0 = time.perf_counter()
        x = state.to(self.device, self.dtype)
        self._x0 = x
        mppi = self.mppi[self.mode]
        with torch.no_grad():
            u = mppi.command(x)
        omega = mppi.omega  # (K,)
        self.last_terms = {k: float((v.mean(0) * omega).sum()) for k, v in self._terms_batch.items()}
        self.diagnostics.update(
            mode=self.mode,
            mode_id=MODES.index(self.mode),
            n_traps=int(self.trap_states.shape[0]),
            trap_weight=float(self.trap_weight),
            n_recoveries=self.n_recoveries,
            arm_weight_a=float(self.bandit.arms[self._arm, 0]),
            plan_s=time.perf_counter() - t0,
            **{f"cost_{k}": v for k, v in self.last_terms.items()},
        )
        return u.detach()


# ----------------------------------------------------------------------------- factory


def error_scale_of(
    dynamics: Any, nx: int, default: float, dtype: torch.dtype = torch.float64
) -> torch.Tensor:
    """E for the prediction-error test: the dynamics' ``mean_abs_error`` where it has one.

    ``dynamics`` may be a bound method of a model (the peg's ``MLPDynamics.predict``): then
    ``dynamics.__self__.mean_abs_error`` (nx,) is used, with entries <= 0 (never trained)
    replaced by ``default``. Otherwise every entry is ``default``.

    Returns:
        (nx,) positive E.
    """
    owner = getattr(dynamics, "__self__", dynamics)
    e = getattr(owner, "mean_abs_error", None)
    fallback = torch.full((nx,), float(default), dtype=dtype)
    if e is None:
        return fallback
    e = torch.as_tensor(e).detach().to("cpu", dtype).reshape(-1)
    if e.shape != (nx,):
        raise ValueError(f"mean_abs_error has shape {tuple(e.shape)}, expected ({nx},)")
    return torch.where(e > 0, e, fallback)


def make_tampc(cfg: Any, binding: Any, tampc_cfg: TAMPCConfig | None = None) -> TAMPC:
    """TAMPC for a run config and a bound task.

    Args:
        cfg: the run config: ``cfg.mppi`` (K, horizon, lambda, noise, bounds), ``cfg.tampc``
            (the task's TAMPC parameters), ``cfg.seed``, ``cfg.device``.
        binding: the task binding: ``dynamics`` f, ``goals()`` (g, 3), ``nx``.
        tampc_cfg: explicit parameters (take precedence over ``cfg.tampc``).

    The goal state holds ``goals[0]`` at the state entries of the first goal component (component
    ``i`` is ``x[3 i : 3 i + 3]`` in every task here: the peg's position, the rope's link ``i``) and
    zeros elsewhere (Q ignores the rest); E is the binding's ``error_scale`` where it has one
    (the error as seen through the run's state estimator), else :func:`error_scale_of`.
    """
    tc = tampc_cfg or cfg.tampc
    nx = int(binding.nx)
    goals = torch.as_tensor(binding.goals(), dtype=torch.float64).reshape(-1, 3)
    goal = torch.zeros(nx, dtype=torch.float64)
    d0 = 3 * int(torch.as_tensor(binding.goal_idx).reshape(-1)[0])
    if d0 + 3 > nx:
        raise ValueError(f"goal component {d0 // 3} has no state entries in a {nx}-d state")
    goal[d0 : min(d0 + 3, nx)] = goals[0, : min(3, nx - d0)]
    e = getattr(binding, "error_scale", None)
    if e is None:
        e = error_scale_of(binding.dynamics, nx, tc.default_error_scale)
    else:
        e = torch.as_tensor(e, dtype=torch.float64).detach().cpu().reshape(-1)
    device = getattr(cfg, "device", "cpu")
    return TAMPC(
        binding.dynamics, goal, e, nx, mppi_cfg=cfg.mppi, cfg=tc, seed=int(getattr(cfg, "seed", 0)),
        device=device,
    )
