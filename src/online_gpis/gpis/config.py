"""The GPIS's configuration: Table II's parameters, the kernel's bounds, and the speed options.

The paper's parameters come first (nu, gamma, delta, D_max, zeta, r_c, the prior); the refit's
(Adam steps and rate, the kernel's bounds); then the speed options, each defaulting to the exact
path (``docs/gpis.md`` measures them; ``docs/extending.md`` says how to add one). They stay one
flat section, ``gpis.<name>``, so that every ``--set gpis.<name>=...`` in the docs and every
recorded ``config.json`` keeps its meaning.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import torch

from online_gpis.config import NEUTRAL, check
from online_gpis.gpis.kernels import SUPPORTED_NU


@dataclass(frozen=True)
class GPISConfig:
    """GPIS parameters. Defaults: Table II, peg column (nu 1.5, gamma 1, D_max 3000)."""

    nu: float = 1.5
    #: dynamics labels (eqs. 2-3)
    gamma: float = 1.0
    delta: float = 1.0
    min_pred_disp: float = 1e-6
    #: the ratio of eq. 2: "distance" (the paper's, |dX_real| / |dX_pred|) or "projection" (the
    #: progress along the predicted direction, dX_real . dX_pred / |dX_pred|^2; an option, not the
    #: paper's: sliding along a wall then reads as obstructed, see docs/results.md) or "split"
    #: (eq. 2's ratio for the visited point, the share of the predicted motion not lost to the
    #: prediction error for the predicted point, blended with eq. 2's by delta; an option, see
    #: gpis.labels.dynamics_labels and docs/results.md)
    label_ratio: Literal["distance", "projection", "split"] = "distance"
    #: contact radius of the visual labels (m)
    r_c: float = 0.01
    #: what "within r_c of P" is measured from: "centre" (the paper's words: the component's
    #: position) or "surface" (the position minus ``component_radius``: for components that are
    #: the centres of bodies of that radius, such as rope links, whose centres never come nearer
    #: than one radius to a surface)
    contact_from: Literal["centre", "surface"] = "centre"
    #: the components' radius (m), for ``contact_from="surface"``
    component_radius: float = 0.0
    #: the visibility test of the visual labels: "scene" (the paper's: visible iff z < D(u, v),
    #: D captured once without robot and object) or "frame" (also nothing nearer the camera in the
    #: current frame: the robot or the object itself hiding the component; an option)
    visibility: Literal["scene", "frame"] = "scene"
    #: clean the dynamics labels with visual labels where the task has a camera (paper III.A.2)
    visual_labels: bool = True
    d_max: int = 3000
    #: confidence of the upper bound mu + Z sigma, Z = Phi^-1(zeta)
    zeta: float = 0.85
    #: prior mean: "constant" (prior_value) or "voxel" (built from a point cloud by the task)
    prior: Literal["constant", "voxel"] = "constant"
    prior_value: float = 0.0
    voxel_size: float = 0.02
    voxel_occupied_value: float = -1.0
    voxel_free_value: float = 1.0
    #: kernel hyperparameters: initial values and bounds
    lengthscale_init: float = 0.05
    outputscale_init: float = 1.0
    noise_init: float = 1e-3
    lengthscale_bounds: tuple[float, float] = (0.005, 1.0)
    outputscale_bounds: tuple[float, float] = (0.01, 10.0)
    noise_bounds: tuple[float, float] = (1e-6, 0.1)
    #: refit: Adam steps on the exact marginal likelihood after each update (0 = fixed kernel)
    fit_steps: int = 3
    fit_lr: float = 0.05
    #: how the refit's loss is differentiated: "closed_form" (gpis.mll: the same loss as
    #: GPyTorch's ExactMarginalLogLikelihood with its closed-form gradient; 1.5-2x faster at
    #: N = 440-1,000, benchmarks/bench_refit.py) or "gpytorch" (autograd through its Cholesky)
    fit_backend: Literal["closed_form", "gpytorch"] = "closed_form"
    min_fit_points: int = 3
    #: goal seeds are never removed by the D_max rule
    pin_goals: bool = True
    #: queries per chunk are chosen so that chunk * N <= chunk_elems (the kernel's working set)
    chunk_elems: int = 1 << 16
    #: screened variance ("screen", "fast"): unit kernels are held for blocks of whole chunks
    #: with block * N <= solve_elems (at least one chunk; 2^19 float64 values = 4 MB), whose rows
    #: are split by the screen and solved once each
    solve_elems: int = 1 << 19
    # --- speed options for large problems (the rope); the defaults keep the exact dense paths
    #: "float64": every query's mean in float64. "float32": calls with var="screen" or "local"
    #: and no gradient evaluate the kernel rows of all queries in float32 with an a-priori error
    #: bound per query (see GPIS._residual32) and recompute in float64 every query whose bound
    #: does not prove ``mean > max(-Z, 0) sigma_max``: every query the collision indicator can
    #: fire on, and every query near it, has its float64 mean; the others hold the float32 value
    #: (error within the reported bound, ``Posterior.mean_err``)
    mean_precision: Literal["float64", "float32"] = "float64"
    #: "mean": var="screen" solves the exact variance wherever mu <= max(-Z, 0) sigma_max.
    #: "bounds" (needs zeta > 0.5): first decides mu + Z sigma <= 0 with upper bounds of sigma,
    #: the prior's sqrt(s2) and the local variance (conditioning on the local_points training
    #: points nearest a block of queries, an upper bound of the exact variance), and solves the
    #: exact variance only for the queries neither bound decides (see GPIS._posterior_tiered)
    screen: Literal["mean", "bounds"] = "mean"
    #: training points conditioned on by the local variance (var="local", screen="bounds")
    local_points: int = 256
    #: queries per local neighbourhood (spatially sorted blocks share one neighbourhood)
    local_block: int = 64
    #: float64 rows recomputed / solved per batch: batch * N <= recheck_elems (at least 256 rows)
    recheck_elems: int = 1 << 21
    #: threads for the query's elementwise chunk loops of the speed paths (0: leave the caller's
    #: setting; 1 avoids the thread overhead of small ops when the caller uses 2)
    chunk_threads: int = field(default=0, metadata=NEUTRAL)
    #: on CPU, the speed paths' float32 mean pass and float64 mean rechecks run in a compiled
    #: one-pass loop (gpis/fused.py: built on first use with the system's C compiler; the same
    #: arithmetic, so the same error bound) when it is available; False, or no compiler: torch's
    #: eager chunks. Threads: chunk_threads, or torch's setting when 0
    fused_kernels: bool = field(default=True, metadata=NEUTRAL)
    #: how float64 kernel matrices are built: the Gram matrix K of each factorisation and the
    #: kernel rows of the speed paths' exact variance solves. "matmul": torch, from the matmul
    #: form of the squared distances (errors ~1e-16 |x - c|^2 / l^2 in a^2, ~3e-8 in k at
    #: neighbouring points for nu 0.5); "compiled": coordinate-wise differences in one compiled
    #: pass (gpis/fused.py; ~1e-16 in k, ~2.6x faster; CPU, else "matmul"). The rope uses it
    kernel_rows: Literal["matmul", "compiled"] = "matmul"
    #: refit on a random subset of this many training points (0: all points, the exact gradient);
    #: a fresh subset each fit(), from a generator seeded with fit_seed
    fit_subset: int = 0
    fit_seed: int = 0

    def __post_init__(self) -> None:
        check(self.nu in SUPPORTED_NU, f"nu must be one of {SUPPORTED_NU}, got {self.nu}")
        check(self.gamma >= 1.0, f"gamma must be >= 1, got {self.gamma}")
        check(0.0 < self.delta <= 1.0, f"delta must be in (0, 1], got {self.delta}")
        check(
            self.label_ratio in ("distance", "projection", "split"),
            f"label_ratio must be 'distance', 'projection' or 'split', got {self.label_ratio!r}",
        )
        check(
            isinstance(self.d_max, int) and not isinstance(self.d_max, bool) and self.d_max >= 1,
            f"d_max must be an integer >= 1, got {self.d_max!r}",
        )
        check(0.0 < self.zeta < 1.0, f"zeta must be in (0, 1), got {self.zeta}")
        check(self.r_c > 0, f"r_c must be > 0, got {self.r_c}")
        check(self.contact_from in ("centre", "surface"),
              f"contact_from must be 'centre' or 'surface', got {self.contact_from!r}")
        check(self.component_radius >= 0, f"component_radius must be >= 0, got {self.component_radius}")
        check(self.visibility in ("scene", "frame"),
              f"visibility must be 'scene' or 'frame', got {self.visibility!r}")
        check(self.voxel_size > 0, f"voxel_size must be > 0, got {self.voxel_size}")
        for name in ("lengthscale", "outputscale", "noise"):
            lo, hi = getattr(self, f"{name}_bounds")
            init = getattr(self, f"{name}_init")
            check(0 < lo < hi, f"{name}_bounds must satisfy 0 < lo < hi, got {(lo, hi)}")
            check(lo < init < hi, f"{name}_init {init} must lie strictly inside {(lo, hi)}")
        check(self.fit_steps >= 0, f"fit_steps must be >= 0, got {self.fit_steps}")
        check(self.fit_lr > 0, f"fit_lr must be > 0, got {self.fit_lr}")
        check(
            self.fit_backend in ("closed_form", "gpytorch"),
            f"fit_backend must be 'closed_form' or 'gpytorch', got {self.fit_backend!r}",
        )
        check(self.chunk_elems >= 1024, f"chunk_elems must be >= 1024, got {self.chunk_elems}")
        check(self.solve_elems >= 1024, f"solve_elems must be >= 1024, got {self.solve_elems}")
        check(
            self.mean_precision in ("float64", "float32"),
            f"mean_precision must be 'float64' or 'float32', got {self.mean_precision!r}",
        )
        check(self.screen in ("mean", "bounds"), f"screen must be 'mean' or 'bounds', got {self.screen!r}")
        check(self.local_points >= 1, f"local_points must be >= 1, got {self.local_points}")
        check(self.local_block >= 1, f"local_block must be >= 1, got {self.local_block}")
        check(self.recheck_elems >= 1024, f"recheck_elems must be >= 1024, got {self.recheck_elems}")
        check(self.chunk_threads >= 0, f"chunk_threads must be >= 0, got {self.chunk_threads}")
        check(
            isinstance(self.fused_kernels, bool),
            f"fused_kernels must be true or false, got {self.fused_kernels!r}",
        )
        check(
            self.kernel_rows in ("matmul", "compiled"),
            f"kernel_rows must be 'matmul' or 'compiled', got {self.kernel_rows!r}",
        )
        check(self.fit_subset >= 0, f"fit_subset must be >= 0, got {self.fit_subset}")

    @property
    def z(self) -> float:
        """Z-score of the confidence zeta."""
        return float(torch.special.ndtri(torch.tensor(self.zeta, dtype=torch.float64)))
