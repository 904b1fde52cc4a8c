"""The GPIS's opt-in speed paths (the rope's): the tiered posterior behind ``var="local"`` and the
float32 / bounds screens, as a mixin of :class:`~online_gpis.gpis.model.GPIS`.

Every decision the controller takes from a query (``J_c``'s set, the obstacle set O, the sign of
``mu + Z sigma``) stays exact on these paths; only values that are rewards (the exploration term)
or that are rechecked in float64 are computed in lower precision. ``docs/gpis.md`` has their
error bounds and speed-ups, ``tests/gpis/test_speed_paths.py`` checks them against the exact path.
The paper's model (fit, factorisation, exact posterior) is :mod:`online_gpis.gpis.model`.
"""

from __future__ import annotations

import math

import torch

from online_gpis.gpis import fused
from online_gpis.gpis.kernels import aug_query, aug_train, matern_unit
from online_gpis.gpis.posterior import FactorCache, Posterior, VarMode

#: unit roundoff of float32
_U32 = 2.0**-24


class _Threads:
    """Sets torch's intra-op threads to ``n`` inside the block (n = 0: leaves them)."""

    def __init__(self, n: int) -> None:
        self.n, self.old = n, 0

    def __enter__(self) -> None:
        if self.n:
            self.old = torch.get_num_threads()
            torch.set_num_threads(self.n)

    def __exit__(self, *exc: object) -> None:
        if self.n:
            torch.set_num_threads(self.old)


def _part1by2(v: torch.Tensor) -> torch.Tensor:
    """Spread the low 21 bits of v (int64) to every third bit (for Morton codes)."""
    v = v & 0x1FFFFF
    v = (v | (v << 32)) & 0x1F00000000FFFF
    v = (v | (v << 16)) & 0x1F0000FF0000FF
    v = (v | (v << 8)) & 0x100F00F00F00F00F
    v = (v | (v << 4)) & 0x10C30C30C30C30C3
    return (v | (v << 2)) & 0x1249249249249249


def _morton_order(q: torch.Tensor) -> torch.Tensor:
    """A permutation (m,) of the points q (m, 3) along a Morton (Z-order) curve."""
    lo = q.min(0).values
    span = float((q.max(0).values - lo).max()) or 1.0
    ijk = ((q - lo) * ((2**21 - 1) / span)).long().clamp_(0, 2**21 - 1)
    code = _part1by2(ijk[:, 0]) | (_part1by2(ijk[:, 1]) << 1) | (_part1by2(ijk[:, 2]) << 2)
    return torch.argsort(code)


class TieredPosterior:
    """The speed paths of :class:`~online_gpis.gpis.model.GPIS` (a mixin: it reads the model's
    ``cfg``, ``prior``, ``device``, ``z`` and the helpers ``_fused``, ``_compiled_rows``,
    ``_fused_threads``, ``_workspace``, ``_solve_var``)."""

    def _tiered(self, var: str) -> bool:
        """Whether a query takes :meth:`_posterior_tiered` (only through the opt-in options)."""
        if var == "local":
            return True
        return var == "screen" and (self.cfg.mean_precision == "float32" or self.cfg.screen == "bounds")

    def _threads(self) -> _Threads:
        return _Threads(self.cfg.chunk_threads)

    def _posterior_tiered(self, q: torch.Tensor, var: VarMode, grad: bool, cache: FactorCache) -> Posterior:
        """var="screen" (with mean_precision="float32" or screen="bounds") or "local" at (M, 3)
        float64 queries; outputs (M,) float64.

        1. The mean of every query: float64 (with the gradient when asked), or float32 kernel rows
           with an a-priori error bound ``eps`` (:meth:`_residual32`, mean_precision="float32").
        2. Every query whose bound does not prove ``mu > t = max(-Z, 0) sigma_max`` (it cannot
           fire) or, with screen="bounds", ``mu + Z sigma_max <= 0`` (it fires with any variance)
           gets its float64 mean (kernel rows recomputed in batches).
        3. screen="bounds" (Z > 0): a candidate (mu <= t) with ``mu + Z sigma_max <= 0`` fires
           whatever its variance; then the local variance (an upper bound) decides the candidates
           with ``mu + Z sigma_loc <= 0``. Only the rest get exact float64 solves, batched.
           screen="mean": every candidate is solved exactly (the dense path's rule).
        4. var="local": every query without an exact variance gets its local variance.
        The collision indicator mu + Z sigma <= 0 is the exact float64 one at every query.
        """
        cfg, s2, z = self.cfg, cache.outputscale, self.z
        m = q.shape[0]
        thr = max(-z, 0.0) * math.sqrt(s2)
        use32 = cfg.mean_precision == "float32" and not grad
        g = None
        if use32:
            with self._threads():
                res, eps = self._residual32(q, cache)
            mean = self.prior(q).to(torch.float64) + res
            need = mean - eps <= thr
            if cfg.screen == "bounds" and z > 0:
                # fires whatever its variance and its float32 rounding: not near the threshold
                need &= mean + eps + z * math.sqrt(s2) > 0
            recheck = torch.nonzero(need).squeeze(-1)
            if recheck.numel():
                with self._threads():
                    mean[recheck] = self._mean64(q[recheck], cache)
                eps[recheck] = 0.0
        else:
            base = self.posterior(q, var="none", grad=grad)
            mean, g = base.mean, base.grad
            eps = None
        cand = mean <= thr
        bounds = cfg.screen == "bounds" and z > 0
        v = torch.full((m,), s2, dtype=torch.float64, device=q.device)
        exact = cand.clone()
        if bounds:
            exact &= mean + z * math.sqrt(s2) > 0  # the rest fire with any variance
        if var == "local":
            v = self._local_var(q, cache)
        elif bounds and exact.any():
            idx = torch.nonzero(exact).squeeze(-1)
            v[idx] = self._local_var(q[idx], cache)
        if bounds:
            # the local variance is an upper bound: where it already gives mu + Z sigma <= 0, the
            # exact variance would too (a relative margin covers its rounding)
            exact &= mean + z * (v * (1 + 1e-9) + 1e-12 * s2).sqrt() > 0
        idx = torch.nonzero(exact).squeeze(-1)
        if idx.numel():
            v[idx] = self._exact_var_rows(q[idx], cache)
        post = Posterior(mean=mean, grad=g)
        post.var = v
        post.upper = mean + z * v.sqrt()
        post.var_exact = exact
        if eps is not None:
            post.mean_err = eps
        return post

    def _residual32(self, q: torch.Tensor, cache: FactorCache) -> tuple[torch.Tensor, torch.Tensor]:
        """The GP part of the mean, ``k(q, X) alpha``, from float32 kernel rows, and a bound
        ``eps`` (M,) on its distance from the exact value. Float64 out.

        Differences are taken coordinate-wise (not the matmul form, whose cancellation near data
        points is too large in float32) on scaled, centred coordinates; with u = 2^-24, R the
        largest |coordinate| and a the scaled distance, the float32 distance errs by at most
        3.5 u (R + a), the kernel value k_u (k_u(a) <= 1, |dk_u/da| <= k_u for nu 0.5 / 1.5 /
        2.5) by 1.01 k_u 3.5 u (R + a) + 8 u k_u, and the N-term float32 dot product by
        N u / (1 - N u) of the sum of |terms|. With S = sum_j |s2 alpha_j| k_u(q, x_j) (the second
        column of the same product) and a k_u(a) <= 1.5:

            |error| <= (N u / (1 - N u) + 10 u + 3.6 u R) S + 5.3 u ||s2 alpha||_1,

        which is doubled for safety (tests/gpis/test_speed_paths.py checks it on problems where
        the float64 mean is known).
        """
        n = cache.x.shape[0]
        if cache.x32 is None:
            xs = (cache.x - cache.centre) * cache.scale
            cache.x32 = xs.to(torch.float32).T.contiguous()  # (3, N)
            cache.w32 = torch.stack([cache.alpha_s, cache.alpha_s.abs()], -1).to(torch.float32)
            cache.r32 = float(xs.abs().max())
            cache.alpha_l1 = float(cache.alpha_s.abs().sum())
        qs = (q - cache.centre) * cache.scale
        r = max(cache.r32, float(qs.abs().max())) if q.shape[0] else cache.r32
        q32 = qs.to(torch.float32)
        xt = cache.x32
        if self._fused(q):
            # the same arithmetic in one pass (coordinate-wise differences, sqrt, exp, any-order sum)
            out = fused.kernel_sums(q32, xt, cache.w32.T, self.cfg.nu, self._fused_threads())
        else:
            out = torch.empty(q.shape[0], 2, dtype=torch.float32, device=q.device)
            step = self._chunk(n)
            for lo in range(0, q.shape[0], step):
                qc = q32[lo : lo + step]
                d = qc[:, 0:1] - xt[0]
                a2 = d * d
                for c in (1, 2):
                    torch.sub(qc[:, c : c + 1], xt[c], out=d)
                    a2.addcmul_(d, d)
                ku, _ = matern_unit(a2, self.cfg.nu)
                torch.mm(ku, cache.w32, out=out[lo : lo + step])
        res = out[:, 0].to(torch.float64)
        gamma = n * _U32 / (1 - n * _U32)
        eps = out[:, 1].to(torch.float64).mul_(2.0 * 1.02 * (gamma + 10 * _U32 + 3.6 * _U32 * r))
        eps.add_(2.0 * 5.3 * _U32 * cache.alpha_l1)
        return res, eps

    @staticmethod
    def _x64t(cache: FactorCache) -> torch.Tensor:
        """(3, N) float64 scaled, centred training coordinates of the compiled loops (made once)."""
        if cache.x64t is None:
            cache.x64t = ((cache.x - cache.centre) * cache.scale).T.contiguous()
        return cache.x64t

    def _rows64(self, q: torch.Tensor, cache: FactorCache):
        """Batches (lo, hi, k_u) of float64 unit kernel rows (b, N) of the queries q (m, 3)."""
        n = cache.x.shape[0]
        step = max(256, self.cfg.recheck_elems // n)
        xt = self._x64t(cache) if self._compiled_rows(q) else None
        for lo in range(0, q.shape[0], step):
            hi = min(lo + step, q.shape[0])
            if xt is not None:
                qs = (q[lo:hi] - cache.centre) * cache.scale
                ku = fused.kernel_rows(qs, xt, self.cfg.nu, 1.0, self._fused_threads())
            else:
                a2 = aug_query(q[lo:hi] - cache.centre, cache.scale) @ cache.x_aug.T
                ku, _ = matern_unit(a2, self.cfg.nu)
            yield lo, hi, ku

    def _mean64(self, q: torch.Tensor, cache: FactorCache) -> torch.Tensor:
        """The float64 posterior mean (m,) at q (m, 3), prior included."""
        mean = self.prior(q).to(torch.float64)
        if self._fused(q):
            qs = (q - cache.centre) * cache.scale
            w = cache.alpha_s[None]
            xt = self._x64t(cache)
            return mean.add_(fused.kernel_sums(qs, xt, w, self.cfg.nu, self._fused_threads())[:, 0])
        for lo, hi, ku in self._rows64(q, cache):
            mean[lo:hi] += ku @ cache.alpha_s
        return mean

    def _exact_var_rows(self, q: torch.Tensor, cache: FactorCache) -> torch.Tensor:
        """The exact float64 variance (m,) at q (m, 3): triangular solves of a few hundred
        right-hand sides per call (the batches of :meth:`_rows64`)."""
        v = torch.empty(q.shape[0], dtype=torch.float64, device=q.device)
        for lo, hi, ku in self._rows64(q, cache):
            v[lo:hi] = self._solve_var(ku, cache)
        return v

    def _local_var(self, q: torch.Tensor, cache: FactorCache) -> torch.Tensor:
        """An upper bound (m,) of the exact latent variance at q (m, 3): the variance given only
        the ``local_points`` training points nearest each block of ``local_block`` queries
        (queries sorted along a Morton curve so that a block is compact). Conditioning on a
        subset of the data never lowers the variance, so this is >= the exact variance (in exact
        arithmetic; a jitter added to a singular local matrix only raises it)."""
        m, n = q.shape[0], cache.x.shape[0]
        if m == 0:
            return torch.empty(0, dtype=torch.float64, device=q.device)
        p = min(self.cfg.local_points, n)
        b = self.cfg.local_block
        s2, scale, nu = cache.outputscale, cache.scale, self.cfg.nu
        order = _morton_order(q)
        nb = -(-m // b)
        pad = torch.cat([order, order[-1:].expand(nb * b - m)])
        out = torch.empty(nb * b, dtype=torch.float64, device=q.device)
        # blocks in groups that keep the (g, p, p) local matrices near recheck_elems values
        group = max(1, self.cfg.recheck_elems // (p * p))
        xc_all = cache.x - cache.centre
        for g0 in range(0, nb, group):
            g1 = min(g0 + group, nb)
            qb = q[pad[g0 * b : g1 * b]].view(g1 - g0, b, 3)  # (g, b, 3)
            cen = qb.mean(1)  # (g, 3)
            d2 = torch.cdist(cen - cache.centre, xc_all)  # (g, N)
            nbr = d2.topk(p, dim=1, largest=False).indices  # (g, p)
            xs = cache.x[nbr] - cen[:, None]  # (g, p, 3), centred on the block
            qq = qb - cen[:, None]
            kss, _ = matern_unit(aug_query(xs, scale) @ aug_train(xs, scale).transpose(1, 2), nu)
            kss.mul_(s2).diagonal(dim1=1, dim2=2).add_(cache.diag)
            chol, info = torch.linalg.cholesky_ex(kss)
            for jitter in (1e-10, 1e-8, 1e-6):
                bad = info != 0
                if not bool(bad.any()):
                    break
                kss[bad] += jitter * s2 * torch.eye(p, dtype=kss.dtype, device=kss.device)
                chol[bad], info[bad] = torch.linalg.cholesky_ex(kss[bad])
            if bool((info != 0).any()):
                raise RuntimeError("a local GPIS kernel matrix is not positive definite even with jitter")
            kq, _ = matern_unit(aug_query(qq, scale) @ aug_train(xs, scale).transpose(1, 2), nu)  # (g, b, p)
            w = torch.linalg.solve_triangular(chol, kq.transpose(1, 2).mul_(s2), upper=False)  # (g, p, b)
            out[g0 * b : g1 * b] = (s2 - w.square_().sum(1)).clamp_min_(0.0).reshape(-1)
        v = torch.empty(m, dtype=torch.float64, device=q.device)
        v[order] = out[:m]
        return v
