"""MLPDynamics: robust scaling, batching, dtypes, persistence and a tiny end-to-end fit."""

from __future__ import annotations

import pytest
import torch

from online_gpis.config import ConfigError
from online_gpis.dynamics.mlp import (
    MLPConfig,
    MLPDynamics,
    TrainConfig,
    robust_min_max,
    train_mlp,
)


def _t(values) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float64)


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_robust_min_max_on_hand_data():
    col = torch.arange(101, dtype=torch.float64)  # 0..100: percentiles are the values themselves
    data = torch.stack([col, 3.0 * col - 7.0, torch.full_like(col, 4.0)], dim=1)  # (101, 3)
    low, scale = robust_min_max(data)
    torch.testing.assert_close(low, _t([2.5, 0.5, 4.0]))
    torch.testing.assert_close(scale, _t([95.0, 285.0, 1.0]))
    z = (data - low) / scale
    torch.testing.assert_close(z[[2, 98]].mean(0)[:2], _t([0.5, 0.5]))
    # 2.5th percentile -> 0 and 97.5th -> 1, on a column whose percentiles fall between samples
    lo, sc = robust_min_max(torch.tensor([[0.0], [10.0]]), 2.5, 97.5)
    torch.testing.assert_close(lo, torch.tensor([0.25]))
    torch.testing.assert_close(sc, torch.tensor([9.5]))


def test_fit_scaling_uses_kept_inputs_and_state_change():
    model = MLPDynamics(MLPConfig(nx=3, nu=1, drop_inputs=(0,))).double()
    col = torch.arange(101, dtype=torch.float64)
    X = torch.stack([1000.0 + col, col, 2.0 * col], dim=1)  # (101, 3)
    u = (col - 50.0).unsqueeze(1)  # (101, 1)
    X_next = X + torch.stack([col, -col, torch.zeros_like(col)], dim=1)
    model.fit_scaling(X, u, X_next)
    # inputs: X[1], X[2], u[0]  (X[0] dropped)
    torch.testing.assert_close(model.in_low, _t([2.5, 5.0, -47.5]))
    torch.testing.assert_close(model.in_scale, _t([95.0, 190.0, 95.0]))
    torch.testing.assert_close(model.out_low, _t([2.5, -97.5, 0.0]))
    # the constant output (X_next[2] == X[2]) gets scale 0: it is predicted exactly
    torch.testing.assert_close(model.out_scale, _t([95.0, 95.0, 0.0]))
    pred = model.predict(X, u)
    torch.testing.assert_close(pred[:, 2], X[:, 2], rtol=0, atol=0)


def test_config_validation():
    with pytest.raises(ConfigError, match="drop_inputs"):
        MLPConfig(nx=3, nu=1, drop_inputs=(3,))
    with pytest.raises(ConfigError, match="hidden"):
        MLPConfig(nx=3, nu=1, hidden=(0,))
    with pytest.raises(ConfigError, match="val_fraction"):
        TrainConfig(val_fraction=1.0)


def _random_model(seed: int = 0) -> MLPDynamics:
    torch.manual_seed(seed)
    model = MLPDynamics(MLPConfig(nx=5, nu=2, hidden=(16, 8), drop_inputs=(0, 1))).double()
    X = torch.randn(200, 5, dtype=torch.float64)
    u = torch.rand(200, 2, dtype=torch.float64) * 2 - 1
    model.fit_scaling(X, u, X + 0.1 * torch.randn(200, 5, dtype=torch.float64))
    return model


def test_batched_equals_looped_and_dtypes():
    model = _random_model()
    X = torch.randn(7, 5, dtype=torch.float64)
    u = torch.rand(7, 2, dtype=torch.float64)
    batched = model.predict(X, u)
    looped = torch.stack([model.predict(X[i : i + 1], u[i : i + 1])[0] for i in range(7)])
    torch.testing.assert_close(batched, looped, rtol=0, atol=1e-12)
    # leading batch dimensions (K, T, nx)
    torch.testing.assert_close(model.predict(X.reshape(7, 1, 5), u.reshape(7, 1, 2))[:, 0], batched)
    # float32 inputs come back as float32, computed in the model's float64
    out32 = model.predict(X.float(), u.float())
    assert out32.dtype == torch.float32
    torch.testing.assert_close(out32, batched.float())
    # a float32 model works on float64 inputs too
    out = model.float().predict(X, u)
    assert out.dtype == torch.float64
    torch.testing.assert_close(out, batched, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="leading"):
        model.predict(X, u[:3])


def test_dropped_inputs_give_translation_invariance():
    model = _random_model()
    X = torch.randn(4, 5, dtype=torch.float64)
    u = torch.rand(4, 2, dtype=torch.float64)
    shift = _t([0.3, -1.2, 0.0, 0.0, 0.0])
    torch.testing.assert_close(model.predict(X + shift, u), model.predict(X, u) + shift)


def test_save_load_round_trip(tmp_path):
    model = _random_model()
    model.mean_abs_error.copy_(torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0]))
    path = tmp_path / "m.pt"
    model.save(path)
    loaded = MLPDynamics.load(path)
    assert loaded.config == model.config
    X = torch.randn(5, 5, dtype=torch.float64)
    u = torch.rand(5, 2, dtype=torch.float64)
    torch.testing.assert_close(loaded.predict(X, u), model.predict(X, u), rtol=0, atol=0)
    torch.testing.assert_close(loaded.mean_abs_error, model.mean_abs_error)


def test_training_reduces_loss_on_linear_data():
    gen = torch.Generator().manual_seed(0)
    A = torch.tensor([[0.0, 0.1], [-0.1, 0.0]], dtype=torch.float64)
    B = torch.tensor([[0.5, 0.0], [0.0, -0.3]], dtype=torch.float64)
    X = torch.randn(600, 2, generator=gen, dtype=torch.float64)
    u = torch.rand(600, 2, generator=gen, dtype=torch.float64) * 2 - 1
    X_next = X + X @ A.T + u @ B.T
    cfg = MLPConfig(nx=2, nu=2, hidden=(32, 32))
    train = TrainConfig(epochs=150, batch_size=100, seed=1)
    model, result = train_mlp(X, u, X_next, cfg, train)
    assert result.n_train == 540 and result.n_val == 60
    assert result.train_loss[-1] < 0.05 * result.train_loss[0]
    assert max(result.val_mae) < 0.05  # dX spans about 1.4 per dimension
    torch.testing.assert_close(model.mean_abs_error, _t(result.train_mae))
    # seeded: the same call gives the same weights
    again, _ = train_mlp(X, u, X_next, cfg, train)
    for p, q in zip(model.parameters(), again.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    model = _random_model()
    X = torch.randn(9, 5, dtype=torch.float64)
    u = torch.rand(9, 2, dtype=torch.float64)
    ref = model.predict(X, u)
    gpu = model.to("cuda")
    out = gpu.predict(X.cuda(), u.cuda())
    assert out.device.type == "cuda"
    torch.testing.assert_close(out.cpu(), ref)


def test_bfloat16_path_equals_autocast_bit_for_bit_and_follows_weight_changes() -> None:
    torch.manual_seed(0)
    model = MLPDynamics(MLPConfig(nx=9, nu=3, hidden=(64, 48))).eval()
    X, u = torch.randn(257, 9), torch.randn(257, 3)
    h = (model._inputs(X, u) - model.in_low) / model.in_scale
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        generic = model.net(h)  # autocast's own casts and out-of-place activations
        fast = model.forward_scaled(X, u)
        assert fast.dtype == torch.bfloat16 and torch.equal(fast, generic)
        # leading batch dimensions, contiguous or not, give autocast's bits too
        X3, u3 = torch.randn(4, 33, 9).transpose(0, 1), torch.randn(4, 33, 3).transpose(0, 1)
        h3 = (model._inputs(X3, u3) - model.in_low) / model.in_scale
        out3 = model.forward_scaled(X3, u3)
        assert out3.shape == (33, 4, 9) and torch.equal(out3, model.net(h3))
    # the cached bfloat16 weights follow an in-place change of the parameters (autocast's own
    # cast cache lives for one context, so the reference is taken in a fresh one)
    with torch.no_grad():
        model.net[0].weight.mul_(1.5)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        changed = model.forward_scaled(X, u)
        assert torch.equal(changed, model.net(h)) and not torch.equal(changed, fast)
    # with autograd on, or outside autocast, the generic network runs (gradients reach the weights)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        model.forward_scaled(X, u).float().sum().backward()
    assert model.net[0].weight.grad is not None
    with torch.no_grad():
        assert model.forward_scaled(X, u).dtype == torch.float32


def test_bfloat16_path_on_non_contiguous_inputs_inference_params_and_data_edits() -> None:
    torch.manual_seed(1)
    model = MLPDynamics(MLPConfig(nx=9, nu=3, hidden=(64, 48))).eval()
    n_in = model.net[0].in_features
    h = torch.randn(4, 33, n_in).transpose(0, 1)  # (33, 4, n_in), not contiguous
    assert not h.is_contiguous()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        # the layout does not change the bits: those of autocast's network on a contiguous
        # input (forward_scaled's inputs always are, from torch.cat); on this non-contiguous
        # 3-D one autocast's own linear adds the bias after rounding the product instead
        assert torch.equal(model._bfloat16_net(h), model._bfloat16_net(h.contiguous()))
        assert torch.equal(model._bfloat16_net(h), model.net(h.contiguous()))
    # an edit through .data bypasses the version counter: clear_bfloat16_cache() makes it seen
    X, u = torch.randn(17, 9), torch.randn(17, 3)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        before = model.forward_scaled(X, u)
    model.net[0].weight.data.mul_(2.0)
    model.clear_bfloat16_cache()
    hx = (model._inputs(X, u) - model.in_low) / model.in_scale
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        after = model.forward_scaled(X, u)
        assert torch.equal(after, model.net(hx)) and not torch.equal(after, before)
    # parameters made under inference_mode have no version counter: autocast's own path runs
    with torch.inference_mode():
        frozen = MLPDynamics(MLPConfig(nx=9, nu=3, hidden=(64, 48))).eval()
    assert frozen.net[0].weight.is_inference()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        hf = (frozen._inputs(X, u) - frozen.in_low) / frozen.in_scale
        assert torch.equal(frozen.forward_scaled(X, u), frozen.net(hf))


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_bfloat16_path_equals_autocast_on_cuda() -> None:
    torch.manual_seed(0)
    model = MLPDynamics(MLPConfig(nx=9, nu=3, hidden=(64, 48))).eval().to("cuda")
    X, u = torch.randn(257, 9, device="cuda"), torch.randn(257, 3, device="cuda")
    h = (model._inputs(X, u) - model.in_low) / model.in_scale
    with torch.no_grad(), torch.autocast("cuda", dtype=torch.bfloat16):
        assert torch.equal(model.forward_scaled(X, u), model.net(h))
