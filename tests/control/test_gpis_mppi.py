"""Closed-loop checks of the GPIS-MPPI controller on the simulator-free point task."""

import pytest
import torch

from online_gpis.control.gpis_mppi import CostConfig, GPISMPPIController
from online_gpis.control.mppi import MPPIConfig
from online_gpis.gpis.model import GPIS, GPISConfig
from online_gpis.tasks.point import PointConfig, PointEnv, point_nominal_dynamics


def _episode(method: str, seed: int, steps: int = 150):
    torch.manual_seed(seed)
    env = PointEnv(PointConfig(max_steps=steps))
    x, _ = env.reset(seed=seed)
    cc = CostConfig(use_uncertainty=method == "gpis", use_gpis=method != "mppi")
    ctrl = GPISMPPIController(
        point_nominal_dynamics(),
        lambda s: s[..., :3].unsqueeze(-2),
        torch.tensor(env.goal).reshape(1, 3),
        torch.tensor([0]),
        GPIS(GPISConfig()),
        nx=3,
        mppi_cfg=MPPIConfig(samples=300, horizon=10),
        cost_cfg=cc,
    )
    xt = torch.tensor(x)
    ctrl.reset(xt)
    u = ctrl.command(xt)
    contacts = 0
    t = 0
    for t in range(steps):  # noqa: B007 - t is the step count after the loop
        x2, _, term, trunc, info = env.step(u.numpy())
        x2t = torch.tensor(x2)
        ctrl.observe(xt, u, x2t)
        u = ctrl.command(x2t)
        xt = x2t
        contacts += info["in_contact"]
        if term or trunc:
            break
    return info["success"], t + 1, ctrl, contacts


@pytest.mark.parametrize("seed", [0, 2])
def test_gpis_goes_around_an_unknown_wall(seed):
    success, steps, ctrl, contacts = _episode("gpis", seed)
    assert success, f"did not reach the goal in {steps} steps"
    assert contacts > 0  # it really met the wall it was never told about
    o, _ = ctrl.gpis.obstacle_set()
    assert o.shape[0] > 0
    # the obstacle points it learned lie at the wall (inflated by the point radius)
    assert ((o[:, 1] > 0.04) & (o[:, 1] < 0.13)).float().mean() > 0.8
    assert {"gpis_update_s", "plan_s", "cost_J_g", "cost_J_e"} <= set(ctrl.diagnostics)


def test_nominal_mppi_is_trapped():
    success, steps, _, contacts = _episode("mppi", 0, steps=60)
    assert not success and contacts > 10


def test_controller_rejects_bad_states():
    _, _, ctrl, _ = _episode("gpis", 0, steps=1)
    with pytest.raises(ValueError, match="NaN"):
        ctrl.command(torch.tensor([0.0, float("nan"), 0.1]))
    with pytest.raises(ValueError, match="shape"):
        ctrl.command(torch.zeros(4))
    with pytest.raises(ValueError, match="next_state"):
        ctrl.observe(torch.zeros(3), torch.zeros(2), torch.tensor([float("inf"), 0.0, 0.0]))
