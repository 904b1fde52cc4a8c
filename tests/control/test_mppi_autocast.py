"""MPPI's rollout_autocast: the dynamics' matrix products in bfloat16, the states in float32."""

from __future__ import annotations

import pytest
import torch

from online_gpis.config import ConfigError
from online_gpis.control.mppi import MPPIConfig, autocast_dynamics, make_mppi


def _mlp() -> torch.nn.Module:
    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Linear(6, 64), torch.nn.Tanh(), torch.nn.Linear(64, 4))


def test_autocast_runs_the_products_in_bfloat16_and_returns_the_states_dtype() -> None:
    net = _mlp()
    seen: list[torch.dtype] = []
    net[2].register_forward_hook(lambda m, i, o: seen.append(o.dtype))

    def f(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return x + 0.01 * net(torch.cat([x, u], -1))

    x, u = torch.randn(128, 4), torch.randn(128, 2)
    assert autocast_dynamics(f, "none") is f
    exact = f(x, u)
    assert seen[-1] == torch.float32
    low = autocast_dynamics(f, "bfloat16")(x, u)
    assert seen[-1] == torch.bfloat16 and low.dtype == torch.float32
    # the residual keeps the state exact; only the 0.01-scaled product carries bf16 rounding
    err = (low - exact).abs().max()
    assert 0 < err < 0.01 * 0.05


def test_rollout_autocast_is_validated_and_reaches_mppi() -> None:
    with pytest.raises(ConfigError, match="rollout_autocast must be 'none' or 'bfloat16'"):
        MPPIConfig(rollout_autocast="float16")
    calls: list[torch.dtype] = []
    net = _mlp()
    net[0].register_forward_hook(lambda m, i, o: calls.append(o.dtype))

    def f(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return x + 0.01 * net(torch.cat([x, u], -1))

    cfg = MPPIConfig(samples=16, horizon=3, rollout_autocast="bfloat16")
    mppi = make_mppi(cfg, 4, f, lambda s, a: s[..., -1, :].square().sum(-1))
    u = mppi.command(torch.zeros(4))
    assert u.shape == (2,) and torch.isfinite(u).all()
    assert calls and set(calls) == {torch.bfloat16}
