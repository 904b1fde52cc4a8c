"""The online GPIS: data set, hyperparameter refits with GPyTorch, and a cached batched posterior.

Design (see ``docs/gpis.md``):

* GPyTorch fits the hyperparameters (Matern lengthscale, output scale, noise; bounded by
  ``Interval`` constraints) by Adam on the exact marginal likelihood of the residual
  ``y - m(X)``, warm-started across updates (the optimiser and its moments persist), with
  Cholesky forced at every size (``max_cholesky_size`` raised, so GPyTorch never silently
  switches to CG). By default the loss's last link (the Gaussian log density of ``K``) is
  differentiated in closed form (``gpis/mll.py``) instead of through the Cholesky factor.
* Once per update the GPIS factorises ``K + s_n^2 I = L L^T`` in float64 and caches
  ``alpha = K^-1 (y - m(X))``.
* Queries never call ``model(x)``: mean, gradient and variance are evaluated by this module's
  own code on chunks of queries (never a whole (M, N) matrix), in float64.
* ``var="screen"``: the collision indicator ``mu + Z sigma <= 0`` can only fire where
  ``mu <= max(-Z, 0) * sigma_max`` (``sigma <= sigma_max = sqrt(s2)``), so the variance is solved
  only there; elsewhere ``var`` reports the prior variance and ``upper`` a value of the right
  (positive) sign. ``Posterior.var_exact`` marks the entries that are exact.
* ``var="fast"``: the variance everywhere: in float64 wherever the indicator can fire (so that
  the upper bound's sign is exact), by float32 triangular solves (about twice as fast) elsewhere;
  for the exploration cost, whose value is a reward and not a decision (error measured in
  ``benchmarks/bench_gpis.py``). Each row is solved once: the unit kernels of a block of
  queries (``solve_elems``) are kept, split by the screen, and solved in two batched calls.

The configuration is :mod:`online_gpis.gpis.config`'s, the query result and the factor cache
:mod:`online_gpis.gpis.posterior`'s, and the rope's opt-in speed paths (``var="local"``, the
float32 and bounds screens) :mod:`online_gpis.gpis.speed`'s; this module is the paper's model.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import gpytorch
import numpy as np
import torch

from online_gpis.gpis import fused
from online_gpis.gpis.config import GPISConfig
from online_gpis.gpis.data import GPISData
from online_gpis.gpis.kernels import (
    aug_query,
    aug_train,
    matern_unit,
)
from online_gpis.gpis.mll import exact_mll_loss
from online_gpis.gpis.posterior import VAR_MODES, FactorCache, Posterior, VarMode
from online_gpis.gpis.prior import ConstantPrior, VoxelGridPrior
from online_gpis.gpis.speed import TieredPosterior

#: the largest query coordinate (m): beyond ~1e154 a squared distance overflows float64 and the
#: posterior would be NaN; far below that every kernel value is 0 (the prior), so refuse instead
QUERY_LIMIT_M = 1e100


class _HyperGP(gpytorch.models.ExactGP):
    """The GPyTorch model used only to fit hyperparameters (zero mean on the residual)."""

    def __init__(self, x: torch.Tensor, y: torch.Tensor, cfg: GPISConfig) -> None:
        lik = gpytorch.likelihoods.GaussianLikelihood(
            noise_constraint=gpytorch.constraints.Interval(*cfg.noise_bounds)
        )
        super().__init__(x, y, lik)
        self.mean_module = gpytorch.means.ZeroMean()
        base = gpytorch.kernels.MaternKernel(
            nu=cfg.nu, lengthscale_constraint=gpytorch.constraints.Interval(*cfg.lengthscale_bounds)
        )
        self.covar_module = gpytorch.kernels.ScaleKernel(
            base, outputscale_constraint=gpytorch.constraints.Interval(*cfg.outputscale_bounds)
        )
        base.lengthscale = cfg.lengthscale_init
        self.covar_module.outputscale = cfg.outputscale_init
        lik.noise = cfg.noise_init

    def forward(self, x: torch.Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


class GPIS(TieredPosterior):
    """Online Gaussian process implicit surface: < 0 inside obstacles, 0 on the surface, > 0 free.

    Example::

        gpis = GPIS(GPISConfig(nu=1.5))
        gpis.seed_goals(torch.tensor([[0.0, 0.2, 0.19]]))
        gpis.update(points, labels)                 # add + refit + refactor
        post = gpis.posterior(x, var="screen", grad=True)   # x (..., 3)
        o, o_grad = gpis.obstacle_set()             # (|O|, 3), (|O|, 3)

    Args:
        cfg: :class:`GPISConfig`.
        prior: a prior mean callable (..., 3) -> (...); defaults to ``ConstantPrior(cfg.prior_value)``.
            ``cfg.prior == "voxel"`` requires a :class:`VoxelGridPrior` here.
        device: where data, factor and queries live.
    """

    def __init__(
        self,
        cfg: GPISConfig | None = None,
        prior: ConstantPrior | VoxelGridPrior | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        self.cfg = cfg or GPISConfig()
        self.device = torch.device(device)
        if prior is None:
            if self.cfg.prior == "voxel":
                raise ValueError(
                    "cfg.prior='voxel' needs a VoxelGridPrior built from the scene's point cloud"
                )
            prior = ConstantPrior(self.cfg.prior_value)
        self.prior = prior.to(self.device) if isinstance(prior, VoxelGridPrior) else prior
        self.data = GPISData(self.cfg.d_max, self.device)
        self.lengthscale = self.cfg.lengthscale_init
        self.outputscale = self.cfg.outputscale_init
        self.noise = self.cfg.noise_init
        self._hyper: _HyperGP | None = None
        self._opt: torch.optim.Optimizer | None = None
        self._cache: FactorCache | None = None
        self._work: torch.Tensor | None = None
        self.z = self.cfg.z
        self.last_loss = float("nan")
        self._fit_gen = torch.Generator().manual_seed(self.cfg.fit_seed)

    # ------------------------------------------------------------------ data

    def __len__(self) -> int:
        return len(self.data)

    def seed_goals(self, goals: torch.Tensor) -> None:
        """Add goal positions (g, 3) with label 1 (paper: goals are assumed reachable)."""
        goals = torch.as_tensor(goals, dtype=torch.float64)
        self.add(goals, torch.ones(goals.shape[0], dtype=torch.float64), pinned=self.cfg.pin_goals)

    def add(
        self, points: torch.Tensor, labels: torch.Tensor, pinned: bool = False, what: str = "add"
    ) -> None:
        """Add points (m, 3) with labels (m,) without refitting. Bad input (see
        gpis.data.validate_points_labels for the accepted ranges): ValueError "<what>: ...", no change."""
        self.data.add(points, labels, pinned=pinned, what=what)
        self._cache = None

    def update(self, points: torch.Tensor, labels: torch.Tensor) -> None:
        """Add data, refit the hyperparameters (``cfg.fit_steps``) and refactor. Atomic: bad input
        (ValueError "update: ...") or a refit/factorisation that raises leaves the model as it was."""
        snap = self._snapshot()
        self.add(points, labels, what="update")
        try:
            self.fit()
        except BaseException:
            self._restore(snap)
            raise

    def _snapshot(self) -> tuple[Any, ...]:
        hyper = None
        if self._hyper is not None:
            hyper = (copy.deepcopy(self._hyper.state_dict()), copy.deepcopy(self._opt.state_dict()))
        return (
            self.data.snapshot(), (self.lengthscale, self.outputscale, self.noise, self.last_loss),
            self._hyper, self._opt, hyper, self._cache, self._fit_gen.get_state(),
        )

    def _restore(self, snap: tuple[Any, ...]) -> None:
        data, scalars, self._hyper, self._opt, hyper, self._cache, gen = snap
        self.data.restore(data)
        self.lengthscale, self.outputscale, self.noise, self.last_loss = scalars
        if hyper is not None:
            self._hyper.load_state_dict(hyper[0])
            self._opt.load_state_dict(hyper[1])
        self._fit_gen.set_state(gen)

    def set_prior(self, prior: ConstantPrior | VoxelGridPrior) -> None:
        """Replace the prior mean; the cached factorisation (alpha) is rebuilt."""
        self.prior = prior.to(self.device) if isinstance(prior, VoxelGridPrior) else prior
        self._cache = None

    # ------------------------------------------------------------------ fitting

    def _residual(self) -> torch.Tensor:
        return self.data.labels - self.prior(self.data.points).to(torch.float64)

    def fit(self, steps: int | None = None) -> None:
        """Refit hyperparameters by Adam on the exact marginal likelihood, then refactor."""
        steps = self.cfg.fit_steps if steps is None else steps
        n = len(self.data)
        if steps > 0 and n >= self.cfg.min_fit_points:
            x, y = self.data.points, self._residual()
            if 0 < self.cfg.fit_subset < n:
                # the refit's gradient from a random subset (an approximation: the hyperparameters
                # steer the posterior, which itself is always exact on all points)
                sub = torch.randperm(n, generator=self._fit_gen)[: self.cfg.fit_subset].sort().values
                sub = sub.to(x.device)
                x, y = x[sub], y[sub]
            if self._hyper is None:
                self._hyper = _HyperGP(x, y, self.cfg).to(device=self.device, dtype=torch.float64)
                self._opt = torch.optim.Adam(self._hyper.parameters(), lr=self.cfg.fit_lr)
            else:
                self._hyper.set_train_data(x, y, strict=False)
            model, opt = self._hyper, self._opt
            assert opt is not None
            model.train()
            mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
            closed = self.cfg.fit_backend == "closed_form"
            with gpytorch.settings.max_cholesky_size(1 << 30), gpytorch.settings.fast_computations(
                log_prob=False, covar_root_decomposition=False, solves=False
            ), gpytorch.settings.lazily_evaluate_kernels(False):  # used whole: ~0.2 ms less per step
                for _ in range(steps):
                    opt.zero_grad(set_to_none=True)
                    loss = exact_mll_loss(model, x, y) if closed else -mll(model(x), y)
                    loss.backward()
                    opt.step()
            self.last_loss = float(loss.detach())
            self.lengthscale = float(model.covar_module.base_kernel.lengthscale.detach().item())
            self.outputscale = float(model.covar_module.outputscale.detach().item())
            self.noise = float(model.likelihood.noise.detach().item())
        self.factorize()

    def set_hyperparameters(
        self, lengthscale: float, outputscale: float, noise: float, refactor: bool = True
    ) -> None:
        """Fix the kernel hyperparameters (e.g. for tests or a frozen kernel)."""
        for name, v in (("lengthscale", lengthscale), ("outputscale", outputscale), ("noise", noise)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")
        self.lengthscale, self.outputscale, self.noise = float(lengthscale), float(outputscale), float(noise)
        self._hyper, self._opt = None, None
        if refactor:
            self.factorize()

    def factorize(self) -> None:
        """Cholesky of K + noise I and alpha, in float64, once per update."""
        n = len(self.data)
        if n == 0:
            self._cache = None
            return
        x = self.data.points
        # the same unit-form kernel as the queries, on centred coordinates (the matmul-form
        # distances lose nothing far from the origin)
        xc = x - x.mean(0)
        scale = math.sqrt(2.0 * self.cfg.nu) / self.lengthscale
        if self._compiled_rows(x):
            xs = xc * scale
            k = fused.kernel_rows(xs, xs.T.contiguous(), self.cfg.nu, self.outputscale,
                                  self._fused_threads())
        else:
            k, _ = matern_unit(aug_query(xc, scale) @ aug_train(xc, scale).T, self.cfg.nu)
            k.mul_(self.outputscale)
        k.diagonal().add_(self.noise)
        chol, info = torch.linalg.cholesky_ex(k)
        diag = self.noise
        if int(info) != 0:
            # duplicated points with tiny noise: add jitter progressively
            for jitter in (1e-10, 1e-8, 1e-6):
                k.diagonal().add_(jitter * self.outputscale)
                diag += jitter * self.outputscale
                chol, info = torch.linalg.cholesky_ex(k)
                if int(info) == 0:
                    break
            else:
                raise RuntimeError("GPIS kernel matrix is not positive definite even with jitter")
        alpha = torch.cholesky_solve(self._residual().unsqueeze(-1), chol).squeeze(-1)
        self._cache = FactorCache(
            x, chol, alpha, None, self.cfg.nu, self.lengthscale, self.outputscale, self.noise, diag
        )

    def _ready(self) -> FactorCache | None:
        if self._cache is None and len(self.data) > 0:
            self.factorize()
        return self._cache

    # ------------------------------------------------------------------ queries (the speed
    # paths of the rope, ``var="local"`` and the float32 / bounds screens, are gpis/speed.py's)

    def _chunk(self, n_train: int) -> int:
        return max(64, self.cfg.chunk_elems // max(n_train, 1))

    @torch.no_grad()
    def posterior(self, x: torch.Tensor, var: VarMode = "none", grad: bool = False) -> Posterior:
        """Posterior at queries x (..., 3); outputs keep x's leading shape and float dtype.

        The outputs carry no autograd graph (the kernels are evaluated in place, into a kept
        workspace): ask for ``grad=True`` for the mean's gradient in closed form.

        Args:
            x: (..., 3) query points.
            var: "none", "all" (exact everywhere), "screen" (exact where the collision
                indicator can fire, prior variance elsewhere) or "fast" (float32 elsewhere);
                see the module doc.
            grad: also return the gradient of the mean (..., 3).
        """
        x = torch.as_tensor(x)
        if x.shape[-1:] != (3,):
            raise ValueError(f"queries must have shape (..., 3), got {tuple(x.shape)}")
        if var not in VAR_MODES:
            raise ValueError(f"var must be one of {VAR_MODES}, got {var!r}")
        out_dtype = x.dtype if x.is_floating_point() else torch.float64
        lead = x.shape[:-1]
        q = x.reshape(-1, 3).to(device=self.device, dtype=torch.float64)  # (M, 3)
        biggest = float(q.abs().max()) if q.numel() else 0.0  # one pass: NaN, inf and size
        if not math.isfinite(biggest):
            raise ValueError("queries contain NaN or infinite values")
        if biggest > QUERY_LIMIT_M:
            raise ValueError(
                f"queries must lie within {QUERY_LIMIT_M:g} m of the origin (got |x| = {biggest:.3g}): "
                "their squared distances would overflow float64 and the posterior read NaN"
            )
        m_total = q.shape[0]
        cache = self._ready()
        if cache is not None and self._tiered(var):
            return self._posterior_tiered(q, var, grad, cache).reshaped(lead, out_dtype)
        if var == "local":  # no data: the prior everywhere, which is exact
            var = "all"
        s2 = self.outputscale
        mean = self.prior(q).to(torch.float64)
        g = torch.zeros(m_total, 3, dtype=torch.float64, device=self.device) if grad else None
        v = None
        if var != "none":
            v = torch.full((m_total,), s2, dtype=torch.float64, device=self.device)
        if cache is not None:
            nu = self.cfg.nu
            n_train = cache.x.shape[0]
            step = self._chunk(n_train)
            # "screen"/"fast": the chunks' unit kernels are kept for a block of about
            # solve_elems / N queries, whose rows are then split by the screen and solved once
            # each, in float64 or float32, with enough right-hand sides per solve to be efficient
            blocked = var in ("screen", "fast")
            block = max(1, self.cfg.solve_elems // (n_train * step)) * step if blocked else step
            kub = self._workspace(min(block, m_total) * n_train).view(-1, n_train) if blocked else None
            for b0 in range(0, m_total, block):
                b1 = min(b0 + block, m_total)
                for lo in range(b0, b1, step):
                    hi = min(lo + step, b1)
                    qc = q[lo:hi] - cache.centre  # (m, 3), centred
                    aq = aug_query(qc, cache.scale)
                    if blocked:
                        a2 = torch.mm(aq, cache.x_aug.T, out=kub[lo - b0 : hi - b0])  # (m, N): a^2
                    else:
                        a2 = aq @ cache.x_aug.T
                    ku, h = matern_unit(a2, nu, grad=grad)  # (m, N): k / s2, gradient weights
                    if blocked and ku.data_ptr() != a2.data_ptr():
                        a2.copy_(ku)
                    mean[lo:hi] += ku @ cache.alpha_s
                    if grad:
                        gh = h @ cache.grad_op  # (m, 4)
                        g[lo:hi] = gh[:, :3] - qc * gh[:, 3:]
                    if var == "all":
                        v[lo:hi] = self._solve_var(ku, cache)
                if blocked:
                    v[b0:b1] = self._block_var(kub[: b1 - b0], mean[b0:b1], var, cache)
        post = Posterior(mean=mean.reshape(lead).to(out_dtype))
        if grad:
            post.grad = g.reshape(*lead, 3).to(out_dtype)
        if v is not None:
            if var in ("screen", "fast") and cache is not None:
                exact = mean <= max(-self.z, 0.0) * math.sqrt(cache.outputscale)
            else:
                exact = torch.ones_like(mean, dtype=torch.bool)
            post.var = v.reshape(lead).to(out_dtype)
            post.upper = (mean + self.z * v.sqrt()).reshape(lead).to(out_dtype)
            post.var_exact = exact.reshape(lead)
        return post

    # ------------------------------------------------------------------ helpers of every path

    def _fused(self, q: torch.Tensor) -> bool:
        """Whether this query's mean sums run in the compiled loop (gpis/fused.py)."""
        return self.cfg.fused_kernels and q.device.type == "cpu" and fused.available()

    def _compiled_rows(self, x: torch.Tensor) -> bool:
        """Whether float64 kernel matrices at x's device are built by gpis/fused.py (cfg.kernel_rows)."""
        return self.cfg.kernel_rows == "compiled" and x.device.type == "cpu" and fused.available()

    def _fused_threads(self) -> int:
        return self.cfg.chunk_threads or torch.get_num_threads()

    def _workspace(self, numel: int) -> torch.Tensor:
        """A float64 buffer of at least ``numel`` elements, kept between queries (a fresh one
        each call costs page faults: ~1 ms per 4 MB here)."""
        stale = self._work is not None and (
            # a buffer made under torch.inference_mode() cannot be written outside it
            self._work.is_inference() and not torch.is_inference_mode_enabled()
        )
        if self._work is None or stale or self._work.numel() < numel:
            self._work = torch.empty(numel, dtype=torch.float64, device=self.device)
        return self._work[:numel]

    def _block_var(
        self, kub: torch.Tensor, mean: torch.Tensor, var: VarMode, cache: FactorCache
    ) -> torch.Tensor:
        """Variance (m,) of a block of unit kernels kub (m, N) whose posterior means are mean (m,):
        exact (float64) for the rows where mu + Z sigma <= 0 is possible; the other rows get the
        prior variance ("screen") or float32 solves ("fast"). Each row is solved once."""
        s2 = cache.outputscale
        exact = mean <= max(-self.z, 0.0) * math.sqrt(s2)  # where mu + Z sigma <= 0 is possible
        n_exact = int(exact.sum())
        if n_exact == exact.numel():
            return self._solve_var(kub, cache)
        v = torch.full_like(mean, s2)
        if n_exact:
            idx = torch.nonzero(exact).squeeze(-1)
            v[idx] = self._solve_var(kub.index_select(0, idx), cache)
        if var == "fast":
            rest = torch.nonzero(~exact).squeeze(-1)
            v[rest] = self._solve_var(kub.index_select(0, rest), cache, torch.float32)
        return v

    @staticmethod
    def _solve_var(ku: torch.Tensor, cache: FactorCache, dtype: torch.dtype = torch.float64) -> torch.Tensor:
        """Latent variance s2 - s2^2 ||L^-1 k_u||^2 for unit kernels ku (m, N) -> (m,), float64
        out (k = s2 k_u); the solves in ``dtype``."""
        s2 = cache.outputscale
        if dtype == torch.float64:
            w = torch.linalg.solve_triangular(cache.chol, ku.T, upper=False)  # (N, m)
            return (s2 - (s2 * s2) * w.square_().sum(0)).clamp_min(0.0)
        if cache.chol32 is None or cache.chol32.dtype != dtype:
            cache.chol32 = cache.chol.T.to(dtype).contiguous()
        # rows on the right, X L^T = k_u: the faster form for low precision (measured)
        w = torch.linalg.solve_triangular(cache.chol32, ku.to(dtype), upper=True, left=False)  # (m, N)
        return (s2 - (s2 * s2) * w.square_().sum(1).double()).clamp_min(0.0)

    def mean(self, x: torch.Tensor) -> torch.Tensor:
        """Posterior mean (...) at x (..., 3)."""
        return self.posterior(x).mean

    def variance(self, x: torch.Tensor) -> torch.Tensor:
        """Exact latent posterior variance (...) at x (..., 3)."""
        return self.posterior(x, var="all").var

    def mean_grad(self, x: torch.Tensor) -> torch.Tensor:
        """Gradient of the posterior mean (..., 3) at x (..., 3)."""
        return self.posterior(x, grad=True).grad

    def upper_bound(self, x: torch.Tensor, exact: bool = True) -> torch.Tensor:
        """mu + Z sigma (...) at x (..., 3); ``exact=False`` screens (sign exact only)."""
        return self.posterior(x, var="all" if exact else "screen").upper

    def obstacle_set(self, use_uncertainty: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        """Training points whose upper bound (or mean) is <= 0, and the GPIS gradient there.

        Returns:
            points (|O|, 3) and gradients (|O|, 3), float64; cached per update.
        """
        cache = self._ready()
        if cache is None:
            empty = torch.zeros(0, 3, dtype=torch.float64, device=self.device)
            return empty, empty
        if use_uncertainty in cache.obstacles:
            return cache.obstacles[use_uncertainty]
        post = self.posterior(cache.x, var="screen" if use_uncertainty else "none", grad=True)
        score = post.upper if use_uncertainty else post.mean
        sel = score <= 0
        cache.obstacles[use_uncertainty] = (cache.x[sel], post.grad[sel])
        return cache.obstacles[use_uncertainty]

    # ------------------------------------------------------------------ I/O

    def state_dict(self) -> dict[str, object]:
        d: dict[str, object] = dict(self.data.state_dict())
        d.update(lengthscale=self.lengthscale, outputscale=self.outputscale, noise=self.noise)
        return d

    @classmethod
    def load_npz(
        cls,
        path: str,
        cfg: GPISConfig | None = None,
        prior: Any | None = None,
        device: torch.device | str = "cpu",
    ) -> GPIS:
        """A GPIS from :meth:`save_npz` output: data and hyperparameters as saved, factorised, not
        refit (so its posterior is the one the run ended with).

        Args:
            cfg: the run's config (its ``nu`` and ``zeta`` must match the file); by default a
                :class:`GPISConfig` with the file's ``nu`` and ``zeta``.
            prior: the prior mean; required when ``cfg.prior == "voxel"`` (the grid is not saved).
        """
        z = np.load(path)
        nu, zeta = float(z["nu"]), float(z["zeta"])
        if cfg is None:
            cfg = GPISConfig(nu=nu, zeta=zeta)
        elif (cfg.nu, cfg.zeta) != (nu, zeta):
            raise ValueError(f"{path}: saved with nu={nu}, zeta={zeta}; cfg has {cfg.nu}, {cfg.zeta}")
        if cfg.prior == "voxel" and prior is None:
            raise ValueError(f"{path}: the voxel prior is not stored in the file; pass prior=")
        gpis = cls(cfg, prior=prior, device=device)
        gpis.data.load_state_dict({k: z[k] for k in ("points", "labels", "pinned", "stamps")})
        gpis.lengthscale = float(z["lengthscale"])
        gpis.outputscale = float(z["outputscale"])
        gpis.noise = float(z["noise"])
        gpis.factorize()
        return gpis

    def save_npz(self, path: str) -> None:
        """Write data and hyperparameters to an ``.npz`` file."""
        sd = self.state_dict()
        np.savez_compressed(
            path,
            **{k: (v.numpy() if torch.is_tensor(v) else np.asarray(v)) for k, v in sd.items()},
            nu=self.cfg.nu,
            zeta=self.cfg.zeta,
        )
