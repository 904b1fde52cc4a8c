"""GPIS-MPPI with several state components (n = 2), T_e > 1 and the choice of s.

The body is a rigid pair of points: the state is the position p (x, y, z) and the components are
p and p + OFFSET (n = 2). The dynamics are tiny analytic maps (no simulator, no learned model) and
the GPIS holds hand-placed data with a fixed kernel, so every expected cost below is worked out
by hand from the GP formulas:

* N coincident training points with labels summing to S, with the constant prior mean m0 and
  nothing else within ~12 lengthscales, give at that point the mean
  ``m0 + s2 (S - N m0) / (N s2 + sn2)`` and the latent variance ``s2 sn2 / (N s2 + sn2)``; far
  from all data the mean is m0 (> 0: the tails of negative data never reach a sign decision)
  and the variance s2.
* With dynamics that ignore u, every MPPI sample rolls out the same trajectory, so the costs of
  ``ctrl.last_terms`` (the MPPI-weighted sums over the samples, weights summing to 1) are the
  cost of that one trajectory.

What the paper's costs say (control/costs.py, control/gpis_mppi.py): J_c counts every (t, i),
t = 1..T, all n components, whose upper bound mu + Z sigma is <= 0 (the mean in the ablation);
J_e = -sum_{t=1..T} sigma^2(x_t^s) of the one component s, chosen every T_e control steps as the
component with the lowest posterior mean at the current state.
"""

from __future__ import annotations

import pytest
import torch

from online_gpis.control.gpis_mppi import CostConfig, GPISMPPIController
from online_gpis.control.mppi import MPPIConfig
from online_gpis.experiments.run import make_config
from online_gpis.gpis.model import GPIS, GPISConfig

S2, SN2, LENGTH = 1.0, 0.01, 0.02  # output scale, noise variance, lengthscale (m)
M0 = 0.1  # constant prior mean of the hand-made scenes
Z_PLANE = 0.5  # every point lies in this plane; all coordinates are exact in float32


def _mean(n: int, label_sum: float) -> float:
    """Posterior mean at n coincident training points (labels summing to label_sum)."""
    return M0 + S2 * (label_sum - n * M0) / (n * S2 + SN2)


def _var(n: int) -> float:
    """Latent posterior variance at n coincident training points (n = 0: the prior's s2)."""
    return S2 * SN2 / (n * S2 + SN2)


def _pair(offset: tuple[float, float, float]):
    off = torch.tensor(offset)

    def components(x: torch.Tensor) -> torch.Tensor:
        p = x[..., :3]
        return torch.stack([p, p + off.to(p)], dim=-2)  # (..., 2, 3)

    return components


def _one(x: torch.Tensor) -> torch.Tensor:
    return x[..., :3].unsqueeze(-2)  # (..., 1, 3): the first point only


def _gpis(points: list[tuple[tuple[float, float, float], float]], **cfg) -> GPIS:
    g = GPIS(GPISConfig(fit_steps=0, prior_value=M0, **cfg))  # fixed kernel: never refitted
    g.add(torch.tensor([p for p, _ in points], dtype=torch.float64),
          torch.tensor([y for _, y in points], dtype=torch.float64))
    g.set_hyperparameters(LENGTH, S2, SN2)
    return g


def _controller(dynamics, components, gpis, goal, goal_idx, horizon, cost, samples=16, nx=3):
    return GPISMPPIController(
        dynamics, components, torch.tensor([goal]), torch.tensor([goal_idx]), gpis, nx=nx,
        mppi_cfg=MPPIConfig(samples=samples, horizon=horizon), cost_cfg=cost,
    )


def _p(x: float, y: float) -> tuple[float, float, float]:
    return (x, y, Z_PLANE)


# --------------------------------------------------------------------- which (t, i) enter J_e, J_c

DRIFT = torch.tensor([0.25, 0.0, 0.0])  # every rollout moves +0.25 m in x per step, whatever u
T_DRIFT = 3
OFF_Y = (0.0, 1.0, 0.0)  # component 1 sits 1 m beside component 0


def _drift(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    return x + DRIFT.to(x)


#: the data at each rollout step t = 0..3 of component 0 (y = 0) and 1 (y = 1): (count, label);
#: None: no data (the prior: mean M0, variance s2). The start's entry is set by ``low``.
SCENE = {
    0: [None, (1, -0.08), (4, -1.0), (2, 1.0)],  # x_1: mean -0.078 < 0, upper bound +0.025 > 0
    1: [None, None, None, (4, -1.0)],
}


def _drift_scene(low: int) -> list[tuple[tuple[float, float, float], float]]:
    """The points of SCENE, plus one point labelled -1 at component ``low``'s x_0: there its
    mean is the lowest at the start, so s = low; step 0 is not part of any cost."""
    pts = [(_p(0.0, float(low)), -1.0)]
    for i, steps in SCENE.items():
        for t, entry in enumerate(steps):
            if entry is not None:
                pts += [(_p(0.25 * t, float(i)), entry[1])] * entry[0]
    return pts


def _scene_var(i: int, t: int) -> float:
    entry = SCENE[i][t]
    return _var(0 if entry is None else entry[0])


def _drift_command(cost: CostConfig, low: int = 1):
    torch.manual_seed(0)
    ctrl = _controller(_drift, _pair(OFF_Y), _gpis(_drift_scene(low)), _p(1.0, 1.0), 1, T_DRIFT, cost)
    x0 = torch.tensor(_p(0.0, 0.0))
    ctrl.reset(x0)
    ctrl.command(x0)
    return ctrl


def test_scene_premises():
    """The hand formulas hold for the scene the cost tests use (else those tests prove nothing)."""
    g = _gpis(_drift_scene(1))
    cells = [(i, t) for i in SCENE for t in range(T_DRIFT + 1)]
    q = torch.tensor([_p(0.25 * t, float(i)) for i, t in cells], dtype=torch.float64)
    post = g.posterior(q, var="all")
    entries = [SCENE[i][t] or (0, 0.0) for i, t in cells]
    entries[cells.index((1, 0))] = (1, -1.0)  # component 1's start (low = 1)
    want_mean = [_mean(n, n * y) for n, y in entries]
    want_var = [_var(n) for n, _ in entries]
    torch.testing.assert_close(post.mean, torch.tensor(want_mean, dtype=torch.float64), rtol=0, atol=1e-7)
    torch.testing.assert_close(post.var, torch.tensor(want_var, dtype=torch.float64), rtol=1e-9, atol=1e-12)
    fires = {c for c, u in zip(cells, post.upper.tolist(), strict=True) if u <= 0}
    assert fires == {(0, 2), (1, 3), (1, 0)}  # the -1 points; the start (1, 0) is no rollout step
    negative = {c for c, m in zip(cells, post.mean.tolist(), strict=True) if m <= 0}
    assert negative == fires | {(0, 1)}  # x_1^0: by its mean only


@pytest.mark.parametrize("exploration_var", ["all", "fast"])
@pytest.mark.parametrize("low", [0, 1])
def test_exploration_cost_sums_steps_1_to_T_of_component_s_only(low, exploration_var):
    """J_e = -sum_{t=1..3} sigma^2(x_t^s), s the component with the lowest mean at x_0.

    Would fail if J_e summed the other component or both, included x_0 (where the -1 point
    is) or dropped x_T, or if s were not the component of the lowest mean."""
    ctrl = _drift_command(CostConfig(exploration_var=exploration_var), low=low)
    assert ctrl.diagnostics["component_s"] == low
    along = {i: [_scene_var(i, t) for t in range(1, T_DRIFT + 1)] for i in SCENE}
    want = -sum(along[low])
    wrong = {
        "other component": -sum(along[1 - low]),
        "both components": -sum(along[0]) - sum(along[1]),
        "x_0 included": want - _var(1),
        "x_T dropped": want + along[low][-1],
    }
    for name, value in wrong.items():  # each at least 50x the tolerance away
        assert abs(value - want) > 1e-3 * abs(want), name
    assert ctrl.last_terms["J_e"] == pytest.approx(want, rel=2e-5)


def test_collision_cost_counts_every_component_at_steps_1_to_T():
    """J_c = C x #{(t, i): t = 1..T, i = 0, 1, mu + Z sigma <= 0} = 2 C (x_2^0 and x_3^1).

    Component 1's x_0 also has an upper bound <= 0 but is the start, not a rollout step: counting
    it gives 3 C; counting one component only gives C; the goal is charged on component 1."""
    cost = CostConfig()
    ctrl = _drift_command(cost, low=1)
    assert ctrl.last_terms["J_c"] == pytest.approx(cost.c * 2, rel=1e-5)
    # J_g on the goal's component (1), steps 1..3: |(0.25 t, 1) - (1, 1)| = 0.75 + 0.5 + 0.25
    assert ctrl.last_terms["J_g"] == pytest.approx(1.5, rel=1e-6)


@pytest.mark.parametrize("method", ["gpis", "gpis-no-uncertainty", "mppi"])
def test_methods_switch_the_cost_terms(method):
    """The three GPIS-MPPI methods as a run config builds them (the point task's cost column):
    the paper's method charges all four terms with the upper bound; the ablation drops J_e and
    decides J_c by the mean (component 0's x_1, mean -0.078 but upper bound +0.025, now counts);
    plain MPPI charges the goal only and learns nothing from a transition."""
    cost = make_config("point", method).cost
    ctrl = _drift_command(cost, low=1)
    terms = set(ctrl.last_terms)
    if method == "gpis":
        assert terms == {"J_g", "J_e", "J_c", "J_o"}
        assert ctrl.last_terms["J_c"] == pytest.approx(2 * cost.c, rel=1e-5)
    elif method == "gpis-no-uncertainty":
        assert terms == {"J_g", "J_c", "J_o"}
        assert ctrl.last_terms["J_c"] == pytest.approx(3 * cost.c, rel=1e-5)
    else:
        assert terms == {"J_g"}
        n = len(ctrl.gpis)
        x = torch.tensor(_p(0.0, 0.0))
        ctrl.observe(x, torch.zeros(2), x + DRIFT)
        assert len(ctrl.gpis) == n
    assert ctrl.last_terms["J_g"] == pytest.approx(1.5, rel=1e-6)


# --------------------------------------------------------------------- T_e: when s is re-chosen

A, B, C = _p(0.0, 0.0), _p(0.5, 0.0), _p(1.0, 0.0)
N_LOW = 4  # points labelled -1 where a component should have the lowest mean
T_STILL = 4


def _still(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    return x.clone()  # the nominal model predicts no motion: labels are "visited, free" only


def _te_run(t_e: int, commands_at_c: int) -> list[tuple[int, float]]:
    """Drive A -> B -> C -> C -> ... and return (s, J_e) of each command from C.

    Data: -1 clusters at component 1's B and at component 0's C, so the lowest mean is
    component 1's at B and component 0's at C. Each observe() adds the visited next components
    with label 1 (the nominal model predicted no motion), so by the k-th command from C
    (k = 0, 1, ...) component 0's C holds N_LOW + 1 + k points and component 1's C holds 1 + k.
    """
    gpis = _gpis([*[(_p(0.5, 1.0), -1.0)] * N_LOW, *[(C, -1.0)] * N_LOW])
    torch.manual_seed(0)
    ctrl = _controller(_still, _pair(OFF_Y), gpis, _p(2.0, 0.0), 0, T_STILL,
                       CostConfig(t_e=t_e, exploration_var="all"))
    a, b, c = (torch.tensor(p) for p in (A, B, C))
    ctrl.reset(a)
    u = ctrl.command(a)
    ctrl.observe(a, u, b)  # step 1: s is chosen for both T_e
    u = ctrl.command(b)
    assert ctrl.diagnostics["component_s"] == 1  # component 1's mean is the lowest at B
    out, prev = [], b
    for _ in range(commands_at_c):
        ctrl.observe(prev, u, c)
        u = ctrl.command(c)
        out.append((ctrl.diagnostics["component_s"], ctrl.last_terms["J_e"]))
        prev = c
    return out


def test_exploration_component_is_rechosen_every_t_e_steps():
    """s is chosen at control steps 1, 1 + T_e, 1 + 2 T_e, ...: with T_e = 1 it follows the
    lowest mean to component 0 at C at once; with T_e = 3 it keeps component 1 (chosen at B,
    step 1) for steps 2 and 3 and switches at step 4. J_e = -T sigma^2(C^s) by hand; the two
    schedules' J_e differ by ~0.03 at step 2 (component 0's C has 5 points, component 1's 1)."""
    def j_e(s: int, k: int) -> float:
        return -T_STILL * (_var(N_LOW + 1 + k) if s == 0 else _var(1 + k))

    every = _te_run(1, 3)
    third = _te_run(3, 3)
    assert [s for s, _ in every] == [0, 0, 0]
    assert [s for s, _ in third] == [1, 1, 0]
    for k in range(3):
        assert every[k][1] == pytest.approx(j_e(0, k), rel=1e-5)
        assert third[k][1] == pytest.approx(j_e(third[k][0], k), rel=1e-5)
    assert third[0][1] - every[0][1] < -0.03  # T_e changes J_e's value, by the hand amount
    assert third[0][1] == pytest.approx(-T_STILL * _var(1), rel=1e-5)


# --------------------------------------------------------------------- an obstacle before one point

STEP = 0.05
OFF_X = (0.5, 0.0, 0.0)  # component 1 sits 50 cm to the right of component 0
WALL_Y = 0.10
WALL_X = (0.35, 0.65)  # in front of component 1 only: 35 cm beside component 0's path x = 0
GOAL = (0.0, 0.5, 0.0)


def _move(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    y = x.clone()
    y[..., :2] += STEP * u
    return y


def _wall_gpis(wall: bool) -> GPIS:
    pts = [(GOAL, 1.0)]
    if wall:  # a wall of points labelled -1, 1 cm apart
        cm = range(round(100 * WALL_X[0]), round(100 * WALL_X[1]) + 1)
        pts += [((i / 100, WALL_Y, 0.0), -1.0) for i in cm]
    g = GPIS(GPISConfig(fit_steps=0))
    g.add(torch.tensor([p for p, _ in pts], dtype=torch.float64),
          torch.tensor([y for _, y in pts], dtype=torch.float64))
    g.set_hyperparameters(0.03, 0.3, 1e-4)
    return g


def _wall_loop(wall: bool, components, seed: int, steps: int, cost: CostConfig | None = None):
    """``steps`` commands from the origin, moving by the nominal model (the true motion here);
    the GPIS already knows the wall, so nothing is observed; no J_e (beta 0) by default."""
    torch.manual_seed(seed)
    cost = cost or CostConfig(beta=0.0)
    ctrl = _controller(_move, components, _wall_gpis(wall), GOAL, 0, 8, cost, samples=64)
    x = torch.zeros(3)
    ctrl.reset(x)
    us, xs = [], [x]
    for _ in range(steps):
        u = ctrl.command(x)
        x = _move(x.unsqueeze(0), u.unsqueeze(0))[0]
        us.append(u)
        xs.append(x)
    return torch.stack(us), torch.stack(xs)


def _second_point_crosses_the_wall(xs: torch.Tensor) -> bool:
    c1 = xs[:, :2] + torch.tensor(OFF_X[:2])
    for a, b in zip(c1[:-1], c1[1:], strict=True):
        if (a[1] - WALL_Y) * (b[1] - WALL_Y) <= 0 and a[1] != b[1]:
            x_cross = a[0] + (WALL_Y - a[1]) / (b[1] - a[1]) * (b[0] - a[0])
            if WALL_X[0] - 0.02 < x_cross < WALL_X[1] + 0.02:
                return True
    return False


def test_an_obstacle_before_the_second_component_changes_the_command():
    """The wall lies 10 cm ahead of component 1 and 35 cm beside component 0's straight path to
    the goal. With J_c the only GPIS term (alpha = beta = 0) and the same MPPI noise (seed),
    the first command must differ from the plan without the wall (measured: by 0.11-1.22 over
    seeds 0-9; 0.35 for seed 0), and must not differ at all for a controller that is told of
    component 0 only (n = 1: none of its samples comes near the wall)."""
    cost = CostConfig(alpha=0.0, beta=0.0)
    free, _ = _wall_loop(False, _pair(OFF_X), seed=0, steps=1, cost=cost)
    walled, _ = _wall_loop(True, _pair(OFF_X), seed=0, steps=1, cost=cost)
    assert float((free[0] - walled[0]).norm()) > 0.2
    free_1, _ = _wall_loop(False, _one, seed=0, steps=1, cost=cost)
    walled_1, _ = _wall_loop(True, _one, seed=0, steps=1, cost=cost)
    assert torch.equal(free_1, walled_1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_second_component_is_kept_out_of_a_known_wall(seed):
    """Closed loop, 14 steps: with both components in the cost, component 1 never crosses the
    wall; the same controller told only of component 0 (n = 1) drives component 1 through it,
    as does the controller without the wall (so the wall really is in its way)."""
    _, both = _wall_loop(True, _pair(OFF_X), seed, steps=14)
    _, first_only = _wall_loop(True, _one, seed, steps=14)
    _, no_wall = _wall_loop(False, _pair(OFF_X), seed, steps=14)
    assert not _second_point_crosses_the_wall(both)
    assert _second_point_crosses_the_wall(first_only)
    assert _second_point_crosses_the_wall(no_wall)
