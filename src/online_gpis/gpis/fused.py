"""One-pass kernel sums on the CPU: ``out[i, c] = sum_j w[c, j] k_u(|q_i - x_j|)``.

The rope's mean pass evaluates the unit Matern kernel at every (rollout point, training point)
pair, 5.6e8 pairs per control step, and reduces each row against one or two weight vectors
(the GP weights and their absolute values, for the float32 error bound of
``GPIS._residual32``). torch's eager kernels do that in ~8 passes over each chunk (differences,
squares, sqrt, exp, product), ~2.3 ns per pair on one core. A compiled loop that keeps each pair
in registers does it in one pass. No maintained library does this well on a CPU: KeOps'
CPU backend, measured on the rope problem, took 8.3 s against torch's 1.6 s (both under the same
load), and ``torch.compile`` of the chunk was slower than eager (``docs/gpis.md``). So the loop is
written here, in ~40 lines of C, compiled on first use with the system's C compiler and loaded
with ``ctypes`` (``online_gpis.native``: no build step at install time, no new dependency).

Arithmetic, which the error bound of ``GPIS._residual32`` assumes: coordinate-wise differences
(not the matmul form), a correctly rounded ``sqrt`` (no ``-ffast-math``, which would let GCC use
a reciprocal-sqrt estimate), the C library's vector ``exp`` (glibc's libmvec on x86-64, a few
ulp; elsewhere the scalar ``exp``), and a sum in any order (``omp simd reduction``; the bound
``N u / (1 - N u)`` of the sum of |terms| holds for every order).
A self-test against float64 runs once after loading; if the compiler, the build or the
self-test fails, :func:`available` is False (:func:`unavailable_reason` says why) and the callers
keep torch's eager chunks, which give the same results to rounding.

Set ``ONLINE_GPIS_FUSED=0`` (or ``ONLINE_GPIS_NATIVE=0``, every compiled kernel) to switch the
compiled path off; the build lands in ``$ONLINE_GPIS_CACHE`` (default ``~/.cache/online_gpis``).
"""

from __future__ import annotations

import ctypes
import math

import torch

from online_gpis import native

_SOURCE = r"""
#include <math.h>
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__GLIBC__)
/* glibc's libmvec has vector exp/expf; declaring them SIMD-callable lets GCC vectorise the loops
   without -ffast-math (which would also swap sqrt for a reciprocal-sqrt estimate) */
__attribute__((simd("notinbranch"))) float expf(float);
__attribute__((simd("notinbranch"))) double exp(double);
#endif
/* out[i*c + k] = sum_j w[k*n + j] * K(|q_i - x_j|), x given as xt (3, n); k < c, c in {1, 2}
   (with c = 1 the second sum re-reads w, so no load leaves the arrays);
   nu2 = 2 nu (1, 3 or 5) picks the unit Matern kernel of a = |q - x| (scaled coordinates). */
#define KSUM(T, NAME, SQRT, EXP)                                                             \
void NAME(const T *q, const T *xt, const T *w, long m, long n, int nu2, int c, T *out) {    \
    const T *x0 = xt, *x1 = xt + n, *x2 = xt + 2 * n, *w0 = w, *w1 = c == 2 ? w + n : w;    \
    for (long i = 0; i < m; ++i) {                                                          \
        const T qx = q[3 * i], qy = q[3 * i + 1], qz = q[3 * i + 2];                         \
        T s0 = 0, s1 = 0;                                                                   \
        if (nu2 == 1) {                                                                     \
            _Pragma("omp simd reduction(+:s0,s1)")                                          \
            for (long j = 0; j < n; ++j) {                                                  \
                T dx = qx - x0[j], dy = qy - x1[j], dz = qz - x2[j];                        \
                T k = EXP(-SQRT(dx * dx + dy * dy + dz * dz));                              \
                s0 += w0[j] * k; s1 += w1[j] * k;                                           \
            }                                                                               \
        } else if (nu2 == 3) {                                                              \
            _Pragma("omp simd reduction(+:s0,s1)")                                          \
            for (long j = 0; j < n; ++j) {                                                  \
                T dx = qx - x0[j], dy = qy - x1[j], dz = qz - x2[j];                        \
                T a = SQRT(dx * dx + dy * dy + dz * dz);                                    \
                T k = (1 + a) * EXP(-a);                                                    \
                s0 += w0[j] * k; s1 += w1[j] * k;                                           \
            }                                                                               \
        } else {                                                                            \
            _Pragma("omp simd reduction(+:s0,s1)")                                          \
            for (long j = 0; j < n; ++j) {                                                  \
                T dx = qx - x0[j], dy = qy - x1[j], dz = qz - x2[j];                        \
                T a2 = dx * dx + dy * dy + dz * dz, a = SQRT(a2);                           \
                T k = (1 + a + a2 / 3) * EXP(-a);                                           \
                s0 += w0[j] * k; s1 += w1[j] * k;                                           \
            }                                                                               \
        }                                                                                   \
        out[c * i] = s0;                                                                    \
        if (c == 2) out[c * i + 1] = s1;                                                    \
    }                                                                                       \
}
KSUM(float, gpis_ksum_f32, sqrtf, expf)
KSUM(double, gpis_ksum_f64, sqrt, exp)

/* out[i*n + j] = s2 * K(|q_i - x_j|) in double: kernel rows (the Gram matrix when q = x) from
   coordinate-wise differences; a row's entries do not depend on the other rows, and the
   differences are taken in the same order whichever point comes first, so K(x, x) is exactly
   symmetric with exactly s2 on its diagonal. */
void gpis_krows_f64(const double *q, const double *xt, long m, long n, int nu2, double s2,
                    double *out) {
    const double *x0 = xt, *x1 = xt + n, *x2 = xt + 2 * n;
    for (long i = 0; i < m; ++i) {
        const double qx = q[3 * i], qy = q[3 * i + 1], qz = q[3 * i + 2];
        double *o = out + i * n;
        if (nu2 == 1) {
            _Pragma("omp simd")
            for (long j = 0; j < n; ++j) {
                double dx = qx - x0[j], dy = qy - x1[j], dz = qz - x2[j];
                o[j] = s2 * exp(-sqrt(dx * dx + dy * dy + dz * dz));
            }
        } else if (nu2 == 3) {
            _Pragma("omp simd")
            for (long j = 0; j < n; ++j) {
                double dx = qx - x0[j], dy = qy - x1[j], dz = qz - x2[j];
                double a = sqrt(dx * dx + dy * dy + dz * dz);
                o[j] = s2 * ((1 + a) * exp(-a));
            }
        } else {
            _Pragma("omp simd")
            for (long j = 0; j < n; ++j) {
                double dx = qx - x0[j], dy = qy - x1[j], dz = qz - x2[j];
                double a2 = dx * dx + dy * dy + dz * dz, a = sqrt(a2);
                o[j] = s2 * ((1 + a + a2 / 3) * exp(-a));
            }
        }
    }
}
"""

_PTR, _LONG, _INT, _DOUBLE = ctypes.c_void_p, ctypes.c_long, ctypes.c_int, ctypes.c_double
_SIGNATURE = [_PTR, _PTR, _PTR, _LONG, _LONG, _INT, _INT, _PTR]
_ROWS_SIGNATURE = [_PTR, _PTR, _LONG, _LONG, _INT, _DOUBLE, _PTR]


def _self_test(lib: ctypes.CDLL) -> None:
    g = torch.Generator().manual_seed(0)
    q, x = (
        torch.randn(37, 3, generator=g, dtype=torch.float64) * 2,
        torch.randn(101, 3, generator=g, dtype=torch.float64) * 2,
    )
    w = torch.randn(2, 101, generator=g, dtype=torch.float64)
    a = ((q[:, None, :] - x[None, :, :]) ** 2).sum(-1).sqrt()  # coordinate-wise, as the loops
    for nu2, k in (
        (1, torch.exp(-a)),
        (3, (1 + a) * torch.exp(-a)),
        (5, (1 + a + a * a / 3) * torch.exp(-a)),
    ):
        ref = k @ w.T
        for dtype, tol in ((torch.float32, 1e-4), (torch.float64, 1e-11)):
            got = _call(lib, q.to(dtype), x.T.contiguous().to(dtype), w.to(dtype), nu2, 1)
            err = float((got.double() - ref).abs().max() / (k @ w.abs().T).max())
            if not err <= tol:
                raise RuntimeError(f"self-test failed (nu {nu2 / 2}, {dtype}): relative error {err:.2e}")
        rows = _call_rows(lib, q, x.T.contiguous(), nu2, 0.7, 1)
        err = float((rows - 0.7 * k).abs().max())
        if not err <= 1e-13:  # a few ulp of exp and sqrt
            raise RuntimeError(f"self-test failed (kernel rows, nu {nu2 / 2}): error {err:.2e}")


def _state() -> tuple[ctypes.CDLL | None, str | None]:
    sig = {"gpis_ksum_f32": _SIGNATURE, "gpis_ksum_f64": _SIGNATURE, "gpis_krows_f64": _ROWS_SIGNATURE}
    return native.load("gpis_fused", _SOURCE, sig, _self_test, switches=("ONLINE_GPIS_FUSED",))


def _load() -> ctypes.CDLL | None:
    return _state()[0]


def available() -> bool:
    """Whether the compiled kernel is built and passed its self-test (builds it on first call)."""
    return _load() is not None


def unavailable_reason() -> str | None:
    """Why :func:`available` is False (None when it is True)."""
    return _state()[1]


def _call(
    lib: ctypes.CDLL, q: torch.Tensor, xt: torch.Tensor, w: torch.Tensor, nu2: int, threads: int
) -> torch.Tensor:
    m, n, c = q.shape[0], xt.shape[1], w.shape[0]
    fn = lib.gpis_ksum_f32 if q.dtype == torch.float32 else lib.gpis_ksum_f64
    out = torch.empty(m, c, dtype=q.dtype)
    isz = q.element_size()

    def run(lo: int, hi: int) -> None:
        fn(
            q.data_ptr() + 3 * lo * isz,
            xt.data_ptr(),
            w.data_ptr(),
            hi - lo,
            n,
            nu2,
            c,
            out.data_ptr() + c * lo * isz,
        )

    native.run_rows(m, threads, run)
    return out


def _call_rows(
    lib: ctypes.CDLL, q: torch.Tensor, xt: torch.Tensor, nu2: int, s2: float, threads: int
) -> torch.Tensor:
    m, n = q.shape[0], xt.shape[1]
    out = torch.empty(m, n, dtype=torch.float64)

    def run(lo: int, hi: int) -> None:
        lib.gpis_krows_f64(q.data_ptr() + 3 * lo * 8, xt.data_ptr(), hi - lo, n, nu2, s2,
                           out.data_ptr() + lo * n * 8)

    native.run_rows(m, threads, run, min_rows=64)
    return out


def _check_nu(nu: float) -> int:
    nu2 = round(2 * nu)
    if nu2 not in (1, 3, 5) or not math.isclose(nu2, 2 * nu):
        raise ValueError(f"Matern nu must be 0.5, 1.5 or 2.5, got {nu}")
    return nu2


def _check_cpu(*ts: torch.Tensor) -> None:
    if any(t.device.type != "cpu" for t in ts):
        raise ValueError("gpis.fused runs on CPU tensors only")


def kernel_rows(
    q: torch.Tensor, xt: torch.Tensor, nu: float, outputscale: float = 1.0, threads: int = 1
) -> torch.Tensor:
    """Float64 kernel rows ``out[i, j] = s2 k_u(|q_i - x_j|)`` (m, N) on the CPU, from
    coordinate-wise differences in one compiled pass. With q the training points themselves it
    is the Gram matrix: exactly symmetric, exactly ``s2`` on the diagonal.

    Args:
        q: (m, 3) float64 scaled query coordinates.
        xt: (3, N) float64 scaled training coordinates.
        nu: 0.5, 1.5 or 2.5.
        outputscale: s2.
        threads: rows are split across this many threads (blocks of at least 64 rows).

    Raises RuntimeError if the compiled kernel is not :func:`available`.
    """
    lib = _load()
    if lib is None:
        raise RuntimeError(f"gpis.fused is not available: {unavailable_reason()}")
    nu2 = _check_nu(nu)
    if q.dtype != torch.float64 or xt.dtype != torch.float64:
        raise ValueError(f"kernel_rows takes float64 q and xt, got {q.dtype} and {xt.dtype}")
    _check_cpu(q, xt)
    if q.ndim != 2 or q.shape[1] != 3 or xt.ndim != 2 or xt.shape[0] != 3:
        raise ValueError(f"expected q (m, 3) and xt (3, N); got {tuple(q.shape)}, {tuple(xt.shape)}")
    if not (math.isfinite(outputscale) and outputscale > 0):
        raise ValueError(f"outputscale must be finite and > 0, got {outputscale}")
    return _call_rows(lib, q.contiguous(), xt.contiguous(), nu2, float(outputscale), max(1, threads))


def kernel_sums(
    q: torch.Tensor, xt: torch.Tensor, w: torch.Tensor, nu: float, threads: int = 1
) -> torch.Tensor:
    """``out[i, c] = sum_j w[c, j] k_u(|q_i - x_j|)`` on the CPU, in q's dtype.

    Args:
        q: (m, 3) scaled query coordinates (float32 or float64).
        xt: (3, N) scaled training coordinates, the same dtype.
        w: (C, N) weights, C in {1, 2}, the same dtype.
        nu: 0.5, 1.5 or 2.5; ``k_u`` as in :func:`online_gpis.gpis.kernels.matern_unit`.
        threads: rows are split across this many threads (blocks of at least 256 rows).

    Returns:
        (m, C). Raises RuntimeError if the compiled kernel is not :func:`available`.
    """
    lib = _load()
    if lib is None:
        raise RuntimeError(f"gpis.fused is not available: {unavailable_reason()}")
    nu2 = _check_nu(nu)
    dtypes = {q.dtype, xt.dtype, w.dtype}
    if len(dtypes) != 1 or q.dtype not in (torch.float32, torch.float64):
        raise ValueError(
            f"q, xt and w must share one dtype, float32 or float64; got {sorted(map(str, dtypes))}"
        )
    _check_cpu(q, xt, w)
    if (
        q.ndim != 2
        or q.shape[1] != 3
        or xt.ndim != 2
        or xt.shape[0] != 3
        or w.ndim != 2
        or w.shape[1] != xt.shape[1]
        or w.shape[0] not in (1, 2)
    ):
        raise ValueError(
            "expected q (m, 3), xt (3, N), w (1 or 2, N); "
            f"got {tuple(q.shape)}, {tuple(xt.shape)}, {tuple(w.shape)}"
        )
    return _call(lib, q.contiguous(), xt.contiguous(), w.contiguous(), nu2, max(1, threads))
