"""A learned nominal dynamics model: an MLP predicting the state change ``dX`` from ``(X, u)``.

Inputs ``(X[keep], u)`` and outputs ``dX`` are scaled per dimension by robust min-max: the
``low_pct`` percentile maps to 0 and the ``high_pct`` percentile to 1, both fitted on the training
split. ``drop_inputs`` removes chosen state dimensions from the network input (for the peg, the
absolute x, y), which makes the model invariant to them:

    X_next = X + s_out * net((concat(X[keep], u) - lo_in) / s_in) + lo_out

>>> model, result = train_mlp(X, u, X_next, MLPConfig(nx=5, nu=2, drop_inputs=(0, 1)))
>>> X_next_hat = model.predict(X, u)          # (B, 5)
>>> model.save("peg_mlp.pt"); model = MLPDynamics.load("peg_mlp.pt")
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from online_gpis.config import check, from_dict, to_dict


@dataclass(frozen=True)
class MLPConfig:
    """Architecture and scaling of :class:`MLPDynamics`.

    Attributes:
        nx: state size.
        nu: control size.
        hidden: hidden layer widths.
        drop_inputs: state dimensions (indices into X) not fed to the network.
        low_pct, high_pct: percentiles (0-100) mapped to 0 and 1 by the robust min-max scaling.
    """

    nx: int
    nu: int
    hidden: tuple[int, ...] = (32, 32)
    drop_inputs: tuple[int, ...] = ()
    low_pct: float = 2.5
    high_pct: float = 97.5

    def __post_init__(self) -> None:
        check(self.nx >= 1, f"nx must be >= 1, got {self.nx}")
        check(self.nu >= 0, f"nu must be >= 0, got {self.nu}")
        check(all(h >= 1 for h in self.hidden), f"hidden widths must be >= 1, got {self.hidden}")
        check(
            all(0 <= d < self.nx for d in self.drop_inputs)
            and len(set(self.drop_inputs)) == len(self.drop_inputs),
            f"drop_inputs must be distinct indices in [0, nx={self.nx}), got {self.drop_inputs}",
        )
        check(
            0 <= self.low_pct < self.high_pct <= 100,
            f"need 0 <= low_pct < high_pct <= 100, got {self.low_pct}, {self.high_pct}",
        )
        check(
            self.nx - len(self.drop_inputs) + self.nu >= 1,
            "the network needs at least one input; drop fewer state dimensions",
        )

    @property
    def keep_inputs(self) -> tuple[int, ...]:
        """State dimensions fed to the network."""
        return tuple(i for i in range(self.nx) if i not in self.drop_inputs)


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation of :func:`train_mlp` (Adam on the MSE of scaled ``dX``).

    Attributes:
        lr: Adam learning rate.
        epochs: passes over the training split.
        batch_size: minibatch size.
        val_fraction: the LAST fraction of the rows is held out (keeps episodes whole).
        seed: seeds the initial weights and the minibatch shuffling.
    """

    lr: float = 1e-3
    epochs: int = 500
    batch_size: int = 500
    val_fraction: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        check(self.lr > 0 and math.isfinite(self.lr), f"lr must be positive, got {self.lr}")
        check(self.epochs >= 1, f"epochs must be >= 1, got {self.epochs}")
        check(self.batch_size >= 1, f"batch_size must be >= 1, got {self.batch_size}")
        check(0 <= self.val_fraction < 1, f"val_fraction must be in [0, 1): {self.val_fraction}")


def robust_min_max(
    data: torch.Tensor,
    low_pct: float = 2.5,
    high_pct: float = 97.5,
    zero_spread_scale: float = 1.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-column offset and scale so that ``(data - low) / scale`` maps the percentiles to 0, 1.

    Args:
        data: (N, d) samples.
        low_pct, high_pct: percentiles in [0, 100].
        zero_spread_scale: scale given to a column whose two percentiles coincide.

    Returns:
        low (d,), scale (d,).
    """
    if data.ndim != 2 or data.shape[0] < 1:
        raise ValueError(f"data must be (N, d) with N >= 1, got {tuple(data.shape)}")
    q = torch.tensor([low_pct / 100, high_pct / 100], dtype=data.dtype, device=data.device)
    low, high = torch.quantile(data, q, dim=0)  # (d,), (d,)
    scale = high - low
    spread = scale > 1e-12 * (1 + high.abs())
    scale = torch.where(spread, scale, torch.full_like(scale, zero_spread_scale))
    return low, scale


def _bfloat16_autocast(device_type: str) -> bool:
    """Whether ``torch.autocast`` to bfloat16 is active for ``device_type`` (``False`` on torch
    before 2.4, which has no per-device query: the network then takes autocast's own path)."""
    try:
        on = torch.is_autocast_enabled(device_type)
        return on and torch.get_autocast_dtype(device_type) == torch.bfloat16
    except (AttributeError, TypeError):
        return False


class MLPDynamics(nn.Module):
    """``X_next = X + dX(X, u)`` with an MLP on robust-min-max-scaled inputs and outputs.

    Args:
        config: architecture; ``nx``, ``nu`` fix the state and control sizes.

    Buffers (all in the model's dtype/device):
        in_low, in_scale: (nx - len(drop_inputs) + nu,) input scaling.
        out_low, out_scale: (nx,) output (dX) scaling; scale 0 marks an output that was
            constant on the training split (predicted as that constant).
        mean_abs_error: (nx,) one-step mean |X_next_hat - X_next| on the training split, in
            state units (set by :func:`train_mlp`; zeros before).
    """

    def __init__(self, config: MLPConfig) -> None:
        super().__init__()
        self.config = config
        self.nx, self.nu = config.nx, config.nu
        n_in = len(config.keep_inputs) + config.nu
        layers: list[nn.Module] = []
        width = n_in
        for h in config.hidden:
            layers += [nn.Linear(width, h), nn.LeakyReLU()]
            width = h
        layers.append(nn.Linear(width, config.nx))
        self.net = nn.Sequential(*layers)
        #: under ``torch.autocast(bfloat16)`` without autograd, run :meth:`_bfloat16_net` (the
        #: same bits as autocast's own path, faster); ``False`` keeps autocast's path (benchmarks)
        self.cached_bfloat16 = True
        self.register_buffer("keep", torch.tensor(config.keep_inputs, dtype=torch.long))
        self.register_buffer("in_low", torch.zeros(n_in))
        self.register_buffer("in_scale", torch.ones(n_in))
        self.register_buffer("out_low", torch.zeros(config.nx))
        self.register_buffer("out_scale", torch.ones(config.nx))
        self.register_buffer("mean_abs_error", torch.zeros(config.nx))

    # ------------------------------------------------------------------ scaling
    def _inputs(self, X: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Raw network inputs (..., n_in) from X (..., nx) and u (..., nu)."""
        return torch.cat([X.index_select(-1, self.keep), u], dim=-1)

    def fit_scaling(self, X: torch.Tensor, u: torch.Tensor, X_next: torch.Tensor) -> None:
        """Fit the robust min-max scaling on training data X (N, nx), u (N, nu), X_next (N, nx)."""
        X, u, X_next = (t.to(self.in_low) for t in (X, u, X_next))
        cfg = self.config
        lo, s = robust_min_max(self._inputs(X, u), cfg.low_pct, cfg.high_pct)
        self.in_low.copy_(lo)
        self.in_scale.copy_(s)
        # an output with no spread (dz in freespace) gets scale 0: predicted as exactly out_low
        lo, s = robust_min_max(X_next - X, cfg.low_pct, cfg.high_pct, zero_spread_scale=0.0)
        self.out_low.copy_(lo)
        self.out_scale.copy_(s)

    def scale_output(self, dX: torch.Tensor) -> torch.Tensor:
        """Scaled targets (..., nx) from state changes dX (..., nx); 0 where the scale is 0."""
        safe = torch.where(self.out_scale > 0, self.out_scale, torch.ones_like(self.out_scale))
        return (dX - self.out_low) / safe

    def forward_scaled(self, X: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Network output in scaled dX units (..., nx), for training losses."""
        h = (self._inputs(X, u) - self.in_low) / self.in_scale
        if (self.cached_bfloat16 and h.dtype == torch.float32 and self.in_low.dtype == torch.float32
                and _bfloat16_autocast(h.device.type) and not torch.is_grad_enabled()):
            return self._bfloat16_net(h)
        return self.net(h)

    def _bfloat16_net(self, h: torch.Tensor) -> torch.Tensor:
        """``self.net(h)`` as ``torch.autocast(dtype=bfloat16)`` computes it, bit for bit, faster.

        Autocast casts each layer's weight and bias to bfloat16 on every call and LeakyReLU
        allocates its output; here the casts are made once, each layer is one ``addmm`` of
        bfloat16 operands and bias, and the activations are applied in place. The result equals
        autocast's on a contiguous ``h``, bit for bit (``tests/dynamics/test_mlp.py`` checks 2-D
        and 3-D inputs on the CPU, and on CUDA where a GPU is present); :meth:`forward_scaled`'s
        ``h`` always is (``torch.cat``). A non-contiguous ``h`` gives the same bits as its
        contiguous copy, where autocast's own linear would add a 3-D input's bias after rounding
        the product. Inference only (no
        autograd). Parameters that are inference tensors (made under ``torch.inference_mode``)
        take autocast's own path.

        The cast weights are kept until a parameter changes: an in-place update (an optimiser's
        step, ``copy_``), ``load_state_dict``, ``.to()`` or a replaced parameter is seen by the
        parameter's storage and version counter. An edit through ``.data`` bypasses the version
        counter and is not seen: call :meth:`clear_bfloat16_cache` after one.

        Args:
            h: scaled inputs (..., n_in), float32.

        Returns:
            (..., nx) bfloat16, like the autocast network's output.
        """
        params = list(self.net.parameters())
        if any(p.is_inference() for p in params):  # no version counter to follow
            return self.net(h)
        key = tuple((p.data_ptr(), p._version, p.device) for p in params)
        cache = getattr(self, "_bf16_cache", None)
        if cache is None or cache[0] != key:
            layers = [
                (m.weight.detach().to(torch.bfloat16).t().contiguous(), m.bias.detach().to(torch.bfloat16))
                for m in self.net if isinstance(m, nn.Linear)
            ]
            slopes = [m.negative_slope for m in self.net if isinstance(m, nn.LeakyReLU)]
            # the cache holds the parameters' storage (detached aliases), so that no new
            # parameter can take a cached one's address
            cache = (key, layers, slopes, [p.detach() for p in params])
            self._bf16_cache = cache
        _, layers, slopes, _ = cache
        lead = h.shape[:-1]
        x = h.reshape(-1, h.shape[-1]).to(torch.bfloat16)
        for i, (w, b) in enumerate(layers):
            x = torch.addmm(b, x, w)  # (B, width) bfloat16
            if i < len(slopes):
                torch.nn.functional.leaky_relu_(x, slopes[i])
        return x.reshape(*lead, x.shape[-1])

    def clear_bfloat16_cache(self) -> None:
        """Drop the cast bfloat16 weights of :meth:`_bfloat16_net` (after an edit through a
        parameter's ``.data``, which the cache cannot see)."""
        self._bf16_cache = None

    # ------------------------------------------------------------------ prediction
    def forward(self, X: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Predict the next state.

        Args:
            X: states (..., nx); any float dtype and device (computed in the model's).
            u: controls (..., nu), same leading shape as X.

        Returns:
            X_next (..., nx) in X's dtype and device.
        """
        if X.shape[-1] != self.nx or u.shape[-1] != self.nu or X.shape[:-1] != u.shape[:-1]:
            raise ValueError(
                f"expected X (..., {self.nx}) and u (..., {self.nu}) with the same leading "
                f"shape, got {tuple(X.shape)} and {tuple(u.shape)}"
            )
        ref = self.in_low
        Xm, um = X.to(ref), u.to(ref)
        dX = self.forward_scaled(Xm, um) * self.out_scale + self.out_low  # (..., nx)
        return (Xm + dX).to(X)

    @torch.no_grad()
    def predict(self, X: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` without autograd: X (B, nx), u (B, nu) -> X_next (B, nx)."""
        return self.forward(X, u)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path, metadata: dict[str, Any] | None = None) -> None:
        """Write config, weights and scaling (float64-safe) to ``path`` (``torch.save``)."""
        state = {k: v.detach().cpu() for k, v in self.state_dict().items()}
        torch.save({"config": to_dict(self.config), "state_dict": state,
                    "metadata": dict(metadata or {})}, Path(path))

    @classmethod
    def load(cls, path: str | Path, map_location: str | torch.device = "cpu") -> MLPDynamics:
        """Read a model written by :meth:`save`; its dtype is the saved one (float32 or 64)."""
        blob = torch.load(Path(path), map_location=map_location, weights_only=True)
        model = cls(from_dict(MLPConfig, blob["config"]))
        dtype = blob["state_dict"]["in_low"].dtype
        model.to(dtype=dtype)
        model.load_state_dict(blob["state_dict"])
        return model.to(map_location)


@dataclass
class TrainResult:
    """What :func:`train_mlp` measured.

    Attributes:
        train_loss: mean scaled MSE per epoch (epochs,).
        val_loss: scaled MSE on the validation split (nan without one).
        val_mae: (nx,) one-step mean |X_next_hat - X_next| on the validation split, state units.
        train_mae: (nx,) the same on the training split (= model.mean_abs_error).
        n_train, n_val: split sizes.
    """

    train_loss: list[float] = field(default_factory=list)
    val_loss: float = math.nan
    val_mae: list[float] = field(default_factory=list)
    train_mae: list[float] = field(default_factory=list)
    n_train: int = 0
    n_val: int = 0


def train_mlp(
    X: torch.Tensor,
    u: torch.Tensor,
    X_next: torch.Tensor,
    config: MLPConfig,
    train: TrainConfig | None = None,
    progress: Any | None = None,
) -> tuple[MLPDynamics, TrainResult]:
    """Fit an :class:`MLPDynamics` to transitions; the last ``val_fraction`` rows validate.

    Args:
        X: states (N, nx).
        u: controls (N, nu).
        X_next: next states (N, nx).
        config: architecture.
        train: optimisation settings (``None``: :class:`TrainConfig` defaults).
        progress: optional callable ``progress(epoch, loss)`` called after every epoch.

    Returns:
        The trained model (in X's dtype) and a :class:`TrainResult`.
    """
    train = TrainConfig() if train is None else train
    n = X.shape[0]
    if X.shape != (n, config.nx) or u.shape != (n, config.nu) or X_next.shape != (n, config.nx):
        raise ValueError(
            f"expected X ({n}, {config.nx}), u ({n}, {config.nu}), X_next ({n}, {config.nx}); "
            f"got {tuple(X.shape)}, {tuple(u.shape)}, {tuple(X_next.shape)}"
        )
    n_val = int(round(n * train.val_fraction))
    n_train = n - n_val
    if n_train < 2:
        raise ValueError(f"need at least 2 training rows, got {n_train}")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(train.seed)
        model = MLPDynamics(config).to(dtype=X.dtype, device=X.device)
    gen = torch.Generator(device="cpu").manual_seed(train.seed)
    Xt, ut, Yt = X[:n_train], u[:n_train], X_next[:n_train]
    model.fit_scaling(Xt, ut, Yt)
    target = model.scale_output(Yt - Xt)  # (n_train, nx)
    opt = torch.optim.Adam(model.parameters(), lr=train.lr)
    result = TrainResult(n_train=n_train, n_val=n_val)
    for epoch in range(train.epochs):
        perm = torch.randperm(n_train, generator=gen).to(X.device)
        total = 0.0
        for start in range(0, n_train, train.batch_size):
            idx = perm[start:start + train.batch_size]
            loss = torch.mean((model.forward_scaled(Xt[idx], ut[idx]) - target[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * idx.numel()
        result.train_loss.append(total / n_train)
        if progress is not None:
            progress(epoch, result.train_loss[-1])
    model.eval()
    with torch.no_grad():
        train_mae = (model(Xt, ut) - Yt).abs().mean(dim=0)  # (nx,)
        model.mean_abs_error.copy_(train_mae)
        result.train_mae = train_mae.tolist()
        if n_val > 0:
            Xv, uv, Yv = X[n_train:], u[n_train:], X_next[n_train:]
            pred = model.forward_scaled(Xv, uv)
            result.val_loss = float(torch.mean((pred - model.scale_output(Yv - Xv)) ** 2))
            result.val_mae = (model(Xv, uv) - Yv).abs().mean(dim=0).tolist()
    return model, result
