"""TAMPC baseline: pure pieces, the bandit, the error GP, mode logic and a closed loop (no simulator)."""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from online_gpis.baselines.tampc import (
    TAMPC,
    ResidualGP,
    TAMPCConfig,
    error_scale_of,
    goal_cost,
    is_stuck,
    make_tampc,
    rbf_unit,
    select_trap,
    trap_unit_cost,
    window_speeds,
)
from online_gpis.baselines.tampc.bandit import KalmanBandit, convex_arms
from online_gpis.config import ConfigError, apply_overrides, to_dict
from online_gpis.control.mppi import MPPIConfig
from online_gpis.settings import task_defaults
from online_gpis.tasks.point import PointConfig, PointEnv, point_nominal_dynamics

torch.set_num_threads(1)

STEP = 0.03
IDX = torch.tensor([0, 1])


def _point_tampc(samples: int = 100, horizon: int = 10, **over) -> TAMPC:
    tc = replace(task_defaults("point", "tampc").tampc, **over)
    e = torch.full((3,), tc.default_error_scale)
    return TAMPC(
        point_nominal_dynamics(STEP), torch.tensor([0.0, 0.2, 0.1]), e, 3,
        MPPIConfig(samples=samples, horizon=horizon), tc, seed=0,
    )


# ----------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    "field,value",
    [("error_threshold", 0.0), ("gp_window", 0), ("stuck_factor", 1.5), ("trap_weight_decay", 0.0),
     ("distance_idx", ()), ("distance_idx", (0, 0)), ("trap_renorm", "nope"), ("bandit_arms", 1),
     ("goal_q", (-1.0,)), ("recovery_slow_factor", 1.0), ("trap_distance", "mid"),
     ("recovery_cost_scale", "entry")],
)
def test_config_validation(field, value):
    with pytest.raises(ConfigError):
        TAMPCConfig(**{field: value})


def test_config_round_trips_through_overrides():
    c = apply_overrides(TAMPCConfig(), ["trap_renorm=exact", "distance_idx=[0, 1, 2]"])
    assert c.trap_renorm == "exact" and c.distance_idx == (0, 1, 2)
    assert to_dict(c)["distance_idx"] == [0, 1, 2]


def test_controller_rejects_mismatched_sizes():
    with pytest.raises(ValueError, match="goal_q"):
        TAMPC(point_nominal_dynamics(), torch.zeros(3), torch.ones(3), 3, cfg=TAMPCConfig())
    with pytest.raises(ValueError, match="error_scale"):
        TAMPC(point_nominal_dynamics(), torch.zeros(3), torch.zeros(3), 3, cfg=_point_tampc().cfg)


# ----------------------------------------------------------------------------- pure pieces


def test_stuck_fires_on_a_stall_not_on_motion():
    v_nom = STEP
    moving = torch.stack([torch.tensor([0.0, STEP * i]) for i in range(12)])
    stall = torch.cat([moving[:4], moving[3:4].expand(8, 2)])  # moves 3 steps then stops
    assert not is_stuck(moving, 5, v_nom, 0.6)
    assert is_stuck(stall, 5, v_nom, 0.6)
    assert not is_stuck(stall[:5], 5, v_nom, 0.6)  # no full window yet
    assert not is_stuck(stall, 5, 0.0, 0.6)  # no nominal speed seen yet
    # sliding along a wall at half speed is slow, oscillating in place is slow too
    slide = torch.stack([torch.tensor([0.5 * STEP * i, 0.0]) for i in range(8)])
    wiggle = torch.stack([torch.tensor([STEP * (i % 2), 0.0]) for i in range(8)])
    assert is_stuck(slide, 5, v_nom, 0.6) and is_stuck(wiggle, 5, v_nom, 0.6)
    assert torch.allclose(window_speeds(moving, 5), torch.full((7,), STEP))


def test_trap_cost_zero_away_positive_toward():
    trap_x = torch.tensor([[0.0, 0.05, 0.1]])
    trap_u = torch.tensor([[0.0, 1.0]])
    x = torch.tensor([[0.0, 0.03, 0.1]]).expand(4, 3)
    u = torch.tensor([[0.0, 1.0], [0.7, 0.7], [0.0, -1.0], [1.0, 0.0]])
    c = trap_unit_cost(x, u, trap_x, trap_u, IDX, 1e5)
    assert c[0] > 0 and c[1] > 0 and c[0] > c[1]
    assert c[2] == 0 and c[3] == 0
    assert torch.isclose(c[0], torch.tensor(1 / 0.02**2))
    # the cap: on the trap state, 1/d^2 is capped at 1e5
    on = trap_unit_cost(trap_x, trap_u, trap_x, trap_u, IDX, 1e5)
    assert torch.isclose(on, torch.tensor([1e5]))
    # batched over (M, K, T) and summed over traps; no traps -> zeros
    xs, us = torch.randn(2, 3, 4, 3), torch.randn(2, 3, 4, 2)
    two = trap_unit_cost(xs, us, trap_x.repeat(2, 1), trap_u.repeat(2, 1), IDX, 1e5)
    one = trap_unit_cost(xs, us, trap_x, trap_u, IDX, 1e5)
    assert two.shape == (2, 3, 4) and torch.allclose(two, 2 * one)
    assert (trap_unit_cost(xs, us, trap_x[:0], trap_u[:0], IDX, 1e5) == 0).all()


def test_goal_cost_matches_a_loop():
    g = torch.tensor([0.0, 0.2, 0.0])
    q = torch.tensor([1.0, 1.0, 0.0])
    xs, us = torch.randn(4, 6, 3, dtype=torch.float64), torch.randn(4, 6, 2, dtype=torch.float64)
    c = goal_cost(xs, us, g.double(), q.double(), 0.01, 50.0)
    for k in range(4):
        ref = sum(float(((xs[k, t] - g) ** 2 * q).sum() + 0.01 * (us[k, t] ** 2).sum()) for t in range(6))
        ref += 50 * float(((xs[k, -1] - g) ** 2 * q).sum())
        assert math.isclose(float(c[k]), ref, rel_tol=1e-12)


def test_select_trap_smallest_displacement_ratio():
    x = torch.zeros(3, 3)
    pred = torch.tensor([[0.03, 0, 0], [0, 0.03, 0], [0.03, 0.03, 0]])
    nxt = torch.tensor([[0.03, 0, 0], [0, 0.003, 0], [0.03, 0.0, 0]])
    assert select_trap(x, nxt, pred, IDX) == 1
    assert select_trap(x[:1], nxt[:1], pred[:1], IDX) is None  # ratio 1: no trap
    assert select_trap(x[:0], nxt[:0], pred[:0], IDX) is None


# ----------------------------------------------------------------------------- bandit


def test_bandit_mean_moves_toward_rewarded_arm():
    arms = convex_arms(100)
    assert torch.equal(arms[0], torch.tensor([1.0, 0.0], dtype=torch.float64))
    assert torch.equal(arms[-1], torch.tensor([0.0, 1.0], dtype=torch.float64))
    assert torch.allclose(arms.sum(1), torch.ones(100, dtype=torch.float64))
    b = KalmanBandit(arms, 0.3, 0.1, generator=torch.Generator().manual_seed(0))
    for _ in range(10):
        b.update(99, 1.0)
        b.update(0, 0.0)
    assert b.mean[99] > 0.8 and abs(float(b.mean[0])) < 0.2
    assert int(torch.argmax(b.mean)) >= 90  # similar arms share the reward
    assert torch.all(torch.diff(b.mean) >= -1e-9)  # monotone between the two one-hot arms
    picks = [b.sample() for _ in range(200)]
    assert np.mean([p >= 50 for p in picks]) > 0.9
    assert torch.allclose(b.cov, b.cov.T)
    b.reset()
    assert (b.mean == 0).all()
    with pytest.raises(ValueError):
        b.update(100, 1.0)


# ----------------------------------------------------------------------------- error GP


def test_residual_gp_matches_gpytorch_and_learns_the_error():
    torch.manual_seed(0)
    gp = ResidualGP(3, 2, 50, 15, 0.1, torch.full((3,), 1e-3), 1e-3)
    for _ in range(60):  # more than the window: only the latest 50 are kept
        x, u = torch.rand(3) * 0.1, torch.rand(2) * 2 - 1
        gp.add(x, u, torch.stack([-STEP * u[0], torch.tensor(0.0), 0.02 * x[1]]))
    assert len(gp) == 50
    for _ in range(10):  # online, 15 Adam steps follow every new point
        gp.fit()
    xs, us = torch.rand(40, 3) * 0.1, torch.rand(40, 2) * 2 - 1
    mean, var = gp.predict(xs, us)
    z = (torch.cat([xs, us], -1).double() - gp.in_mean) / gp.in_scale
    with torch.no_grad():
        ref = gp.likelihood(gp.model(z.expand(3, -1, -1)))
    assert torch.allclose(mean, ref.mean, atol=1e-8) and torch.allclose(var, ref.variance, atol=1e-8)
    err = (mean.T * gp.out_scale + gp.out_mean)[:, 0].float()
    assert torch.allclose(err, -STEP * us[:, 0], atol=5e-3)
    s = gp.sample(xs, us)
    assert s.shape == (40, 3) and s.dtype == torch.float32
    assert s[:, 1].abs().max() < 1e-2  # a dimension f gets right stays at the E scale


_STALLED_WINDOW = Path(__file__).parent / "data" / "tampc_stalled_window.npz"


def _gp_from_stalled_window() -> tuple[ResidualGP, torch.Tensor]:
    """The error GP of Peg-T seed 3 under ``trap_renorm="exact"`` at step 203, where its fit
    failed before the fix: 50 transitions of a peg stalled against the bar, with the
    hyperparameters its previous fit left (one lengthscale ~1e-6, the noise at its floor)."""
    saved = np.load(_STALLED_WINDOW)
    window = torch.from_numpy(saved["window"])  # (50, 5 + 2 + 5)
    gp = ResidualGP(5, 2, 50, 15, 0.1, torch.full((5,), 1e-3), 1e-3)
    for row in window:
        gp.add(row[:5], row[5:7], row[7:])
    gp.steps = 0
    gp.fit()  # builds the model; no Adam step
    state = {k[len("param:"):]: torch.from_numpy(saved[k]) for k in saved.files if k.startswith("param:")}
    gp.model.load_state_dict(state)
    gp.steps = 15
    return gp, window


def test_residual_gp_fits_a_stalled_window_past_gpytorchs_cancellation_limit():
    gp, window = _gp_from_stalled_window()
    x = ((window[:, :7] - gp.in_mean) / gp.in_scale).expand(5, -1, -1)
    kern = gp.model.covar_module
    z = x / kern.base_kernel.lengthscale.detach()
    assert float(z.square().sum(-1).max()) > 1e12  # the regime the fallback is for
    gp.model.train()
    gp.model.explicit_distances = True
    with torch.no_grad():
        covar = gp.model(x).covariance_matrix  # (5, 50, 50)
    gp.model.explicit_distances = False
    exact = kern.outputscale.detach()[:, None, None] * torch.exp(
        -0.5 * (z.unsqueeze(-2) - z.unsqueeze(-3)).square().sum(-1))
    assert torch.allclose(covar, exact, rtol=0, atol=1e-14)
    noise = gp.likelihood.noise.detach().reshape(5, 1, 1) * torch.eye(50, dtype=torch.float64)
    assert bool((torch.linalg.eigvalsh(covar + noise) > 0).all())
    gp.fit()  # 15 Adam steps on the MLL: raised NotPSDError before the fallback
    assert gp.explicit_steps >= 1
    xs = window[:, :5]
    mean, var = gp.predict(xs, torch.zeros(50, 2, dtype=torch.float64))
    assert torch.isfinite(mean).all() and torch.isfinite(var).all() and bool((var >= 0).all())


def test_residual_gp_fit_keeps_gpytorchs_form_where_it_works():
    """A fit gpytorch's own covariance gets through takes no explicit step: the recorded TAMPC
    trials reproduce."""
    torch.manual_seed(1)
    gp = ResidualGP(3, 2, 50, 15, 0.1, torch.full((3,), 1e-3), 1e-3)
    for _ in range(50):
        gp.add(torch.rand(3) * 0.1, torch.rand(2) * 2 - 1, torch.rand(3) * 1e-3)
    for _ in range(5):
        gp.fit()
    assert gp.explicit_steps == 0 and not gp.model.explicit_distances


# ----------------------------------------------------------------------------- mode logic


def _step(ctrl: TAMPC, x: torch.Tensor, u: torch.Tensor, blocked: bool = False) -> torch.Tensor:
    xn = x.clone()
    if not blocked:
        xn[:2] += STEP * u
    ctrl.observe(x, u, xn)
    return xn


def _stalled_inputs() -> torch.Tensor:
    """(50, 7) inputs in lengthscale units as a stalled robot makes them (found in a Peg-U run):
    a few clusters of near-identical transitions, one dimension scaled by a ~1e-6 lengthscale."""
    g = torch.Generator().manual_seed(0)
    scale = torch.tensor([0.3, 1e6, 0, 0.2, 100, 1.5, 2.0], dtype=torch.float64)
    jitter = torch.tensor([0.01, 0, 0, 0.01, 1, 0.1, 0.1], dtype=torch.float64)
    for _ in range(10):  # the 10th draw of this recipe makes cdist's matmul-form Gram indefinite
        base = torch.randn(12, 7, generator=g, dtype=torch.float64) * scale
        idx = torch.randint(0, 12, (50,), generator=g)
        z = base[idx] + torch.randn(50, 7, generator=g, dtype=torch.float64) * jitter
    return z


def test_rbf_gram_stays_positive_definite_for_huge_scaled_inputs():
    zs = _stalled_inputs()
    eye = torch.eye(50, dtype=torch.float64)
    naive = 1.2 * torch.exp(-0.5 * torch.cdist(zs, zs) ** 2) + 1e-4 * eye  # cdist's matmul form
    assert torch.linalg.eigvalsh(naive).min() < 0  # the failure this guards against
    exact = torch.exp(-0.5 * ((zs[:, None] - zs[None]) ** 2).sum(-1))
    k = rbf_unit(zs, zs)
    assert torch.allclose(k, exact, atol=1e-12, rtol=0)
    assert torch.linalg.eigvalsh(1.2 * k + 1e-4 * eye).min() > 0
    # ordinary inputs take the matmul path and agree with the explicit form too
    za, zb = torch.randn(3, 40, 7, dtype=torch.float64), torch.randn(3, 30, 7, dtype=torch.float64)
    ref = torch.exp(-0.5 * ((za[:, :, None] - zb[:, None]) ** 2).sum(-1))
    assert torch.allclose(rbf_unit(za, zb), ref, atol=1e-12, rtol=0)


def test_mode_transitions():
    ctrl = _point_tampc(gp_steps=2)
    x = torch.tensor([0.0, -0.3, 0.1])
    ctrl.reset(x)
    up = torch.tensor([0.0, 1.0])
    for _ in range(6):
        x = _step(ctrl, x, up)
    assert ctrl.mode == "nominal" and math.isclose(ctrl.v_nom, STEP, rel_tol=1e-4)
    x = _step(ctrl, x, torch.zeros(2), blocked=True)  # zero effort: no evidence
    assert ctrl.mode == "nominal"
    x = _step(ctrl, x, up, blocked=True)  # large error with effort
    assert ctrl.mode == "local" and ctrl.diagnostics["pred_error"] > 12.3
    assert len(ctrl.gp) > 0 and ctrl.gp.model is not None
    x = _step(ctrl, x, -up)
    x = _step(ctrl, x, -up)
    assert ctrl.mode == "local"
    x = _step(ctrl, x, torch.zeros(2))  # zero effort neither counts nor resets
    assert ctrl.mode == "local"
    x = _step(ctrl, x, -up)
    assert ctrl.mode == "nominal"
    u = ctrl.command(x)
    assert u.shape == (2,) and ctrl.diagnostics["mode"] == "nominal"


def test_stuck_enters_recovery_stores_trap_and_exits():
    ctrl = _point_tampc(gp_steps=2)
    x = torch.tensor([0.0, -0.3, 0.1])
    ctrl.reset(x)
    up = torch.tensor([0.0, 1.0])
    nominal: deque[tuple[torch.Tensor, torch.Tensor]] = deque(maxlen=ctrl.cfg.n_nominal_targets)

    def step(x, u, blocked=False):  # records the (state, action) pairs taken in nominal mode
        if ctrl.mode == "nominal":
            nominal.append((x, u))
        return _step(ctrl, x, u, blocked)

    for _ in range(6):
        x = step(x, up)
    wall_x = x.clone()
    for _ in range(6):  # keep pushing into a wall
        x = step(x, up, blocked=True)
    assert ctrl.mode == "recovery"
    assert ctrl.trap_states.shape == (1, 3) and torch.allclose(ctrl.trap_states[0], wall_x)
    assert torch.allclose(ctrl.trap_actions[0], up)
    rec = ctrl.mppi["recovery"]
    assert rec.T == 5 and rec.M == 10
    # the recovery costs by hand on the planned rollouts: (a) the last n_nominal_targets states
    # taken in nominal mode, (b) the largest-move states since local mode began (all blocked
    # here: wall_x); squared planar distance to the nearest target, + terminal weight x last
    # step; the bandit's arm (re-drawn every thompson_every steps) weights them
    targets = {"rec_a": torch.stack([s for s, _ in nominal]), "rec_b": wall_x.unsqueeze(0)}
    seen: set[str] = set()
    for _ in range(ctrl.cfg.recovery_max_steps - 2):  # stay blocked until both were charged
        u = ctrl.command(x)
        assert u.shape == (2,) and {"n_traps", "trap_weight", "plan_s"} <= set(ctrl.diagnostics)
        pos = rec.states[..., IDX]  # (M, K, T, 2)
        charged = {k for k in targets if k in ctrl.last_terms}
        w_a = ctrl.diagnostics["arm_weight_a"]
        assert charged == {k for k, w in (("rec_a", w_a), ("rec_b", 1 - w_a)) if w > 0}
        for name in charged:
            d2 = ((pos[..., None, :] - targets[name][:, IDX]) ** 2).sum(-1).amin(-1)  # (M, K, T)
            j = d2.sum(-1) + ctrl.cfg.terminal_weight * d2[..., -1]
            assert math.isclose(ctrl.last_terms[name], float((j.mean(0) * rec.omega).sum()), rel_tol=1e-5)
        seen |= charged
        if len(seen) == 2:
            break
        x = _step(ctrl, x, u, blocked=True)
        assert ctrl.mode == "recovery"
    assert seen == {"rec_a", "rec_b"}
    w_old = ctrl.trap_weight
    down = torch.tensor([0.3, -1.0])
    for _ in range(3):  # recognised steps end recovery
        x = _step(ctrl, x, down)
    assert ctrl.mode == "nominal" and ctrl.n_recoveries == 1
    # the weight was renormalised at the last nominal states (quirk: divided once more by the
    # old weight)
    exact = dataclasses.replace(ctrl.cfg, trap_renorm="exact")
    s = torch.stack([s for s, _ in nominal])
    a = torch.stack([a for _, a in nominal])
    goal = float((((s - ctrl.goal) ** 2 * ctrl.q).sum(-1) + exact.control_r * (a**2).sum(-1)).mean())
    unit = float(trap_unit_cost(s, a, ctrl.trap_states, ctrl.trap_actions, IDX, 1e5).mean())
    assert math.isclose(ctrl.trap_weight, goal / unit / w_old, rel_tol=1e-5)


def test_recovery_ends_after_max_steps():
    ctrl = _point_tampc(gp_steps=1, samples=50)
    x = torch.tensor([0.0, -0.3, 0.1])
    ctrl.reset(x)
    up = torch.tensor([0.0, 1.0])
    for _ in range(6):
        x = _step(ctrl, x, up)
    while ctrl.mode != "recovery":
        x = _step(ctrl, x, up, blocked=True)
    for i in range(20):
        assert ctrl.mode == "recovery", i
        x = _step(ctrl, x, up, blocked=True)
    assert ctrl.mode == "nominal"


# ----------------------------------------------------------------------------- factory


def test_make_tampc_reads_task_mppi_and_error_scale():
    class Model:
        mean_abs_error = torch.tensor([1e-3, 2e-3, 0.0, 0.5, 0.5])

        def predict(self, x, u):
            y = x.clone()
            y[:, :2] += STEP * u
            return y

    cfg = SimpleNamespace(
        task="peg-u", seed=3, device="cpu", mppi=MPPIConfig(samples=64, horizon=15),
        tampc=task_defaults("peg-u", "tampc").tampc,
    )
    binding = SimpleNamespace(
        dynamics=Model().predict, goals=lambda: torch.tensor([[0.0, 0.2, 0.19]]), nx=5,
        goal_idx=torch.tensor([0]),
    )
    ctrl = make_tampc(cfg, binding)
    assert ctrl.cfg.speed_window == 15 and ctrl.mppi["nominal"].K == 64 and ctrl.mppi["local"].T == 15
    assert torch.allclose(ctrl.goal, torch.tensor([0.0, 0.2, 0.19, 0.0, 0.0]))
    assert torch.allclose(ctrl.error_scale, torch.tensor([1e-3, 2e-3, 1e-3, 0.5, 0.5]))
    e = error_scale_of(point_nominal_dynamics(), 3, 2e-4)
    assert e.dtype == torch.float64 and torch.allclose(e, torch.full((3,), 2e-4, dtype=torch.float64))
    x = torch.tensor([0.0, -0.05, 0.19, 0.0, 0.0])
    ctrl.reset(x)
    assert ctrl.command(x).shape == (2,)


# ----------------------------------------------------------------------------- closed loop


def test_closed_loop_point_escapes_the_wall():
    torch.manual_seed(0)
    env = PointEnv(PointConfig(start=(0.0, -0.25), max_steps=200))
    obs, _ = env.reset(seed=0)
    ctrl = _point_tampc(samples=200, horizon=10)
    x = torch.tensor(obs, dtype=torch.float32)
    ctrl.reset(x)
    u = ctrl.command(x)
    modes: list[str] = []
    traj: list[torch.Tensor] = []
    trap_after: int | None = None
    success = False
    for _ in range(200):
        obs, _, _, _, info = env.step(u.numpy().astype(np.float64))
        xn = torch.tensor(obs, dtype=torch.float32)
        ctrl.observe(x, u, xn)
        modes.append(ctrl.mode)
        traj.append(xn)
        if ctrl.n_recoveries >= 1 and trap_after is None:
            trap_after = len(traj)
        if info["success"]:
            success = True
            break
        u = ctrl.command(xn)
        x = xn
    assert "local" in modes and "recovery" in modes
    assert ctrl.trap_states.shape[0] >= 1
    trap = ctrl.trap_states[0, :2]
    assert abs(float(trap[1]) - (0.07 - 0.015)) < 0.02  # the first trap is at the wall's face
    later = torch.stack(traj[trap_after:])[:, :2]
    assert float((later - trap).norm(dim=-1).max()) > 0.1  # it left the trap region
    assert success and len(traj) < 200


def test_run_episode_smoke(tmp_path):
    from online_gpis.experiments.run import make_config, run_episode

    cfg = make_config("point", "tampc", 0, ["mppi.samples=64", "max_steps=25", "figure=false"])
    s = run_episode(cfg, tmp_path, progress=False)
    assert s["method"] == "tampc" and s["steps"] >= 1
    header = (tmp_path / "steps.csv").read_text().splitlines()[0].split(",")
    assert {"mode", "n_traps", "trap_weight", "plan_s"} <= set(header)



def test_make_tampc_puts_the_goal_at_the_goal_components_entries():
    """The rope's goal component is link 12: its state entries 36:39 hold the goal."""
    cfg = SimpleNamespace(
        task="rope", seed=0, device="cpu", mppi=MPPIConfig(samples=16, horizon=3, noise_sigma=(0.1,) * 2,
                                                         u_min=(-1.0,) * 2, u_max=(1.0,) * 2),
        tampc=TAMPCConfig(goal_q=(0.0,) * 36 + (1.0,) * 3 + (0.0,) * 3, distance_idx=(36, 37, 38)),
    )
    binding = SimpleNamespace(
        dynamics=lambda x, u: x, goals=lambda: torch.tensor([[0.75, 0.0, 0.95]]), nx=42,
        goal_idx=torch.tensor([12]),
    )
    ctrl = make_tampc(cfg, binding)
    expect = torch.zeros(42, dtype=ctrl.goal.dtype)
    expect[36:39] = torch.tensor([0.75, 0.0, 0.95])
    assert torch.equal(ctrl.goal, expect)
    binding.goal_idx = torch.tensor([20])
    with pytest.raises(ValueError, match="no state entries"):
        make_tampc(cfg, binding)


# ----------------------------------------------------------------------------- options of the audit


def test_goal_cost_terminal_control_adds_the_last_control_term():
    g, q = torch.tensor([0.0, 0.2, 0.0]), torch.tensor([1.0, 1.0, 0.0])
    xs, us = torch.randn(4, 6, 3, dtype=torch.float64), torch.randn(4, 6, 2, dtype=torch.float64)
    base = goal_cost(xs, us, g.double(), q.double(), 0.01, 50.0)
    full = goal_cost(xs, us, g.double(), q.double(), 0.01, 50.0, terminal_control=True)
    torch.testing.assert_close(full - base, 50.0 * 0.01 * (us[:, -1] ** 2).sum(-1))


def _trapped(**over) -> tuple[TAMPC, torch.Tensor]:
    """A point TAMPC that pushed into a wall until recovery, and the state it stalled at."""
    ctrl = _point_tampc(gp_steps=2, **over)
    x = torch.tensor([0.0, -0.3, 0.1])
    ctrl.reset(x)
    up = torch.tensor([0.0, 1.0])
    for _ in range(6):
        x = _step(ctrl, x, up)
    for _ in range(6):
        x = _step(ctrl, x, up, blocked=True)
    assert ctrl.mode == "recovery" and ctrl.trap_states.shape[0] == 1
    return ctrl, x


def test_trap_distance_pre_or_post_action():
    """"pre" measures d at the state an action starts from, "post" at the state it reaches."""
    ctrls = {}
    for where in ("pre", "post"):
        ctrl, x = _trapped(trap_distance=where)
        states = torch.stack([x + torch.tensor([0.0, 0.01 * (t + 1), 0.0]) for t in range(3)])
        states, acts = states.reshape(1, 1, 3, 3), torch.tensor([0.0, 1.0]).expand(1, 1, 3, 2)
        starts = torch.cat([x.reshape(1, 1, 1, 3), states[:, :, :-1]], dim=2)
        at = states if where == "post" else starts
        unit = trap_unit_cost(at, acts, ctrl.trap_states, ctrl.trap_actions, IDX, 1e5)
        want = ctrl.trap_weight * unit.sum(-1)
        torch.testing.assert_close(ctrl.trap_cost(states, acts, start=x), want)
        ctrls[where] = ctrl
    pre = ctrls["pre"].trap_cost(states, acts, start=x)
    assert not torch.allclose(pre, ctrls["post"].trap_cost(states, acts, start=x))
    # without ``start``: the state of the last command
    last = ctrls["pre"].command(x)
    assert last.shape == (2,)
    torch.testing.assert_close(ctrls["pre"].trap_cost(states, acts), pre)


def test_recovery_cost_scale_step_counts_nominal_steps():
    """"step": holding still d from the nearest target costs (d / v_nom)^2 (one nominal step away
    at every step of the horizon costs 1); "none" leaves the squared distances (~1e-3 m^2)."""
    for scale in ("step", "none"):
        ctrl, x = _trapped(recovery_cost_scale=scale)
        assert ctrl.bandit.arms[0].tolist() == [1.0, 0.0]  # the one-hot arm of cost (a)
        h, wt = ctrl.cfg.recovery_horizon, ctrl.cfg.terminal_weight
        away = x + torch.tensor([0.05, 0.0, 0.0])  # 5 cm beside the stall (a nominal target)
        j = ctrl.recovery_cost(away.expand(1, 1, h, 3).clone(), torch.zeros(1, 1, h, 2), arm=0)
        targets_a, _ = ctrl.recovery_targets
        d2 = float(((targets_a[:, :2] - away[:2]) ** 2).sum(-1).min())
        want = d2 / ctrl.v_nom**2 if scale == "step" else (h + wt) * d2
        assert math.isclose(float(j), want, rel_tol=1e-5)
        if scale == "step":  # 5 cm at v_nom 3 cm per step: (5 / 3)^2
            assert math.isclose(float(j), (0.05 / ctrl.v_nom) ** 2, rel_tol=1e-4)
