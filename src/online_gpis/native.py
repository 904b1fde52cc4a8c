"""Small C kernels compiled on first use, for the few hot loops no maintained library runs well
on a CPU (``gpis/fused.py``: the GPIS mean pass; ``baselines/partial_sdf.py``: trilinear field
look-ups). Each is a C source string, built with the system's C compiler into a cache folder,
loaded with ``ctypes`` and checked by a self-test; callers fall back to torch when it is not
available, so nothing here is needed to run the project.

Flags: ``-O3 -fno-math-errno -fno-trapping-math -fopenmp-simd`` plus ``-march=native`` (the
build is keyed by the CPU's flags), never ``-ffast-math`` (it lets GCC replace sqrt by an
estimate, and linking with it flushes denormals to zero for the whole process).

Environment: ``ONLINE_GPIS_NATIVE=0`` switches every compiled kernel off (``ONLINE_GPIS_FUSED=0``
is accepted for the GPIS's), ``ONLINE_GPIS_CACHE`` is the build folder (default
``~/.cache/online_gpis``), ``CC`` the compiler (default gcc, cc or clang on PATH).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

_lock = threading.Lock()
#: name -> (library or None, reason it is unavailable or None)
_loaded: dict[str, tuple[ctypes.CDLL | None, str | None]] = {}
_pool: ThreadPoolExecutor | None = None
_pool_size = 0


def run_rows(m: int, threads: int, fn: Callable[[int, int], None], min_rows: int = 256) -> None:
    """Call ``fn(lo, hi)`` on contiguous row ranges covering ``range(m)``, split across up to
    ``threads`` threads (ranges of at least ``min_rows``). ctypes releases the GIL during a call,
    so the ranges run in parallel; each row is handled by one call, so results do not depend on
    the thread count."""
    global _pool, _pool_size
    parts = max(1, min(threads, m // max(min_rows, 1)))
    if parts == 1:
        fn(0, m)
        return
    with _lock:
        if _pool is None or _pool_size < parts:
            if _pool is not None:
                _pool.shutdown(wait=False)
            _pool, _pool_size = ThreadPoolExecutor(max_workers=parts, thread_name_prefix="native"), parts
        pool = _pool
    bounds = [round(m * i / parts) for i in range(parts + 1)]
    for f in [pool.submit(fn, lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]:
        f.result()


def _flags() -> list[list[str]]:
    """Compiler flag sets to try, best first (portable fallbacks last)."""
    common = ["-O3", "-fPIC", "-fno-math-errno", "-fno-trapping-math", "-fopenmp-simd"]
    if platform.machine() in ("x86_64", "AMD64"):
        return [common + ["-march=native", "-mprefer-vector-width=512"], common]
    return [common + ["-mcpu=native"], common]


def _cpu_key() -> str:
    try:
        text = Path("/proc/cpuinfo").read_text()
        flags = next((ln for ln in text.splitlines() if ln.startswith(("flags", "Features"))), "")
    except OSError:
        flags = ""
    return platform.machine() + flags


def _build(name: str, source: str, cc: str) -> Path:
    cache = Path(os.environ.get("ONLINE_GPIS_CACHE", Path.home() / ".cache" / "online_gpis"))
    cache.mkdir(parents=True, exist_ok=True)
    errors = []
    for flags in _flags():
        key = hashlib.sha256("\0".join([source, cc, *flags, _cpu_key()]).encode()).hexdigest()[:16]
        so = cache / f"{name}-{key}.so"
        if so.exists():
            return so
        with tempfile.TemporaryDirectory(dir=cache) as tmp:
            src, obj, out = Path(tmp, "k.c"), Path(tmp, "k.o"), Path(tmp, "k.so")
            src.write_text(source)
            steps = (
                [cc, "-c", *flags, str(src), "-o", str(obj)],
                [cc, "-shared", str(obj), "-o", str(out), "-lm"],
            )
            try:
                for cmd in steps:
                    subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=120)
            except (subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError) as exc:
                errors.append(f"{' '.join(flags)}: {getattr(exc, 'stderr', '') or exc}".strip())
                continue
            os.replace(out, so)  # atomic: concurrent sweep workers may build at once
            return so
    raise RuntimeError("; ".join(errors))


def load(
    name: str,
    source: str,
    signatures: dict[str, Sequence[type]],
    self_test: Callable[[ctypes.CDLL], None],
    switches: Sequence[str] = (),
) -> tuple[ctypes.CDLL | None, str | None]:
    """Build (once per source, compiler and CPU) and load a C library; cached per process.

    Args:
        name: the library's name (the cache file's prefix).
        source: its C source.
        signatures: function name -> ctypes argument types (every function returns void).
        self_test: called with the loaded library; raises RuntimeError if its results are wrong.
        switches: extra environment variables that switch it off when set to "0".

    Returns:
        (library, None), or (None, why it is unavailable).
    """
    with _lock:
        if name in _loaded:
            return _loaded[name]
        result: tuple[ctypes.CDLL | None, str | None]
        off = next((v for v in ("ONLINE_GPIS_NATIVE", *switches) if os.environ.get(v, "1") == "0"), None)
        cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc") or shutil.which("clang")
        if off is not None:
            result = (None, f"switched off by {off}=0")
        elif cc is None:
            result = (None, "no C compiler (gcc, cc or clang) on PATH")
        else:
            try:
                lib = ctypes.CDLL(str(_build(name, source, cc)))
                for fname, args in signatures.items():
                    fn = getattr(lib, fname)
                    fn.argtypes = list(args)
                    fn.restype = None
                self_test(lib)
                result = (lib, None)
            except (RuntimeError, OSError, AttributeError) as exc:
                result = (None, f"the compiled kernel could not be built or failed its self-test: {exc}")
        _loaded[name] = result
        return result
