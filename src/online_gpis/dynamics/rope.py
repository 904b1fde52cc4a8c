"""The rope's nominal dynamics: the paper's MLP (3 layers, hidden 512) in the rope's own frame.

State ``X (..., 81)``: the 25 link centres (75, link-major xyz) then the two tool positions (left,
right; 6). Control ``u (..., 6) = [dp_left, dp_right]`` (m). The MLP sees the rope relative to its
centroid (links and tools minus the links' centroid), so free-space motion is translation
invariant, and predicts the links' change; the tools move by exactly ``u`` (the robot's IK
tracks them)::

    X_rel = X - centroid(links)             (links and tools)
    links_next = links + MLP(X_rel, u)[:75]
    tools_next = tools + u

``load_rope_dynamics`` returns the weights made by ``scripts/train_rope_dynamics.py`` (command,
seed, data size and errors in ``weights/rope_mlp.json``).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from online_gpis.dynamics.mlp import MLPConfig, MLPDynamics

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
ROPE_WEIGHTS = WEIGHTS_DIR / "rope_mlp.pt"

N_LINKS = 25
NX = 3 * N_LINKS + 6
NU = 6

#: The paper's model: 3 linear layers, hidden size 512 (IV.B).
ROPE_MLP_CONFIG = MLPConfig(nx=NX, nu=NU, hidden=(512, 512))


def to_relative(X: torch.Tensor) -> torch.Tensor:
    """(..., 81) -> (..., 81): links and tools minus the links' centroid."""
    links = X[..., : 3 * N_LINKS].unflatten(-1, (N_LINKS, 3))  # (..., 25, 3)
    c = links.mean(-2, keepdim=True)  # (..., 1, 3)
    tools = X[..., 3 * N_LINKS :].unflatten(-1, (2, 3))  # (..., 2, 3)
    return torch.cat([(links - c).flatten(-2), (tools - c).flatten(-2)], -1)


def relative_targets(X: torch.Tensor, X_next: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Training pairs for the MLP: inputs X_rel (N, 81) and targets X_rel + (X_next - X)."""
    xr = to_relative(X)
    return xr, xr + (X_next - X)


class RopeDynamics(nn.Module):
    """f(X (..., 81), u (..., 6)) -> X_next (..., 81); batched, any device and float dtype.

    Args:
        mlp: an :class:`MLPDynamics` with ``nx = 81``, ``nu = 6`` trained on
            :func:`relative_targets`.
    """

    def __init__(self, mlp: MLPDynamics) -> None:
        super().__init__()
        if (mlp.nx, mlp.nu) != (NX, NU):
            raise ValueError(f"rope MLP must have nx={NX}, nu={NU}, got {mlp.nx}, {mlp.nu}")
        self.mlp = mlp

    @property
    def mean_abs_error(self) -> torch.Tensor:
        """(81,) one-step mean absolute error on the training split (links; tools exact)."""
        e = self.mlp.mean_abs_error.clone()
        e[3 * N_LINKS :] = 0.0
        return e

    def forward(self, X: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        if X.shape[-1] != NX or u.shape[-1] != NU or X.shape[:-1] != u.shape[:-1]:
            raise ValueError(
                f"expected X (..., {NX}) and u (..., {NU}) with the same leading shape, "
                f"got {tuple(X.shape)} and {tuple(u.shape)}"
            )
        xr = to_relative(X)
        d_links = (self.mlp(xr, u) - xr)[..., : 3 * N_LINKS]
        return torch.cat([X[..., : 3 * N_LINKS] + d_links, X[..., 3 * N_LINKS :] + u], -1)

    def predict(self, X: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Alias of ``forward`` (the nominal-dynamics callable of the controllers)."""
        return self.forward(X, u)


def link_components(X: torch.Tensor) -> torch.Tensor:
    """(..., 81) -> (..., 25, 3): the GPIS's components are the link centres."""
    return X[..., : 3 * N_LINKS].unflatten(-1, (N_LINKS, 3))


def load_rope_dynamics(
    path: str | Path | None = None, device: str | torch.device = "cpu", dtype: torch.dtype | None = None
) -> RopeDynamics:
    """The shipped rope dynamics (``weights/rope_mlp.pt``), in eval mode."""
    path = ROPE_WEIGHTS if path is None else Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"rope dynamics weights {path} not found; run scripts/train_rope_dynamics.py")
    model = RopeDynamics(MLPDynamics.load(path, map_location=device)).eval()
    if dtype is not None:
        model = model.to(dtype=dtype)
    return model
