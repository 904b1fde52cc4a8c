"""The shipped peg dynamics: it loads, and predicts the freespace displacement 0.03 u."""

from __future__ import annotations

import pytest
import torch

from online_gpis.dynamics.peg import load_peg_dynamics, peg_dynamics_info


def test_shipped_weights_load_with_their_record():
    model = load_peg_dynamics()
    assert (model.nx, model.nu) == (5, 2)
    assert model.config.drop_inputs == (0, 1)
    assert model.mean_abs_error.shape == (5,) and torch.all(model.mean_abs_error > 0)
    info = peg_dynamics_info()
    assert {"command", "seed", "data", "val_mae", "versions"} <= set(info)
    assert info["data"]["episodes"] * info["data"]["steps"] >= info["data"]["rows"] > 0


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_shipped_weights_predict_freespace_displacement(dtype):
    model = load_peg_dynamics()
    u = torch.tensor([[1.0, 0.0], [0.0, -1.0], [-0.6, 0.6], [0.4, 0.9], [-0.8, -0.3]], dtype=dtype)
    # the hand at rest height, far from the origin (x, y are not inputs), after a move along u
    friction = 4.9 * u / u.norm(dim=1, keepdim=True)  # N, the sliding reaction of the last move
    xy = torch.tensor([[0.3, -0.2]], dtype=dtype).expand(5, 2)
    z = torch.full((5, 1), 0.195, dtype=dtype)
    X = torch.cat([xy, z, friction], dim=1)  # (5, 5)
    X_next = model.predict(X, u)
    assert X_next.dtype == dtype and X_next.shape == (5, 5)
    torch.testing.assert_close(X_next[:, :2] - X[:, :2], 0.03 * u, atol=3e-3, rtol=0)
    assert torch.all((X_next[:, 2] - X[:, 2]).abs() < 2e-3)
