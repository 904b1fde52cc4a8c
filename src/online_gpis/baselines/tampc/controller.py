"""The TAMPC controller (nominal / local / recovery modes) and its factory."""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

import torch
from pytorch_mppi import MPPI

from online_gpis.baselines.tampc.bandit import KalmanBandit, convex_arms
from online_gpis.baselines.tampc.config import MODES, Mode, TAMPCConfig
from online_gpis.baselines.tampc.costs import goal_cost, is_stuck, select_trap, trap_unit_cost
from online_gpis.baselines.tampc.residual_gp import ResidualGP
from online_gpis.control.base import Controller
from online_gpis.control.mppi import MPPIConfig, make_mppi
from online_gpis.control.settings import ControlBinding, ControlSettings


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
        return make_mppi(self.mppi_cfg, self.nx, dynamics, cost, self.device, horizon=horizon,
                         rollout_samples=m)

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


class TAMPCSettings(ControlSettings, Protocol):
    """The run settings TAMPC's factory reads: the common ones and its own section."""

    @property
    def tampc(self) -> TAMPCConfig: ...


def make_tampc(cfg: TAMPCSettings, binding: ControlBinding, tampc_cfg: TAMPCConfig | None = None) -> TAMPC:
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
