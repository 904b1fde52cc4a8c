"""Where sweep trials run: in this process, in a local process pool, or as Ray tasks.

An executor maps a picklable function over items and yields results as they complete; it knows
nothing about trials or files, so every executor produces the same trial folders (the function
it runs, :func:`online_gpis.experiments.sweep.execute_trial`, writes them).

>>> with make_executor("local", workers=2) as ex:
...     for result in ex.imap_unordered(fn, items):
...         ...

Each worker process runs torch with one thread (``OMP_NUM_THREADS=1``), so ``workers``
processes use about ``workers`` cores.

Local workers never outlive the sweep: each one exits within a second of its parent's death
(even by SIGKILL, which no handler sees), and leaving the ``with`` block on an exception
(Ctrl-C, SIGTERM) terminates them at once instead of waiting for their running trials. An
orphaned worker would otherwise keep running trials and writing folders while a resumed sweep,
no longer locked out, runs the same trials.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Literal

ExecutorName = Literal["local", "ray"]
EXECUTORS: tuple[str, ...] = ("local", "ray")

_THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


#: exit status of a local worker that found its parent gone
ORPHAN_EXIT = 75
#: seconds an aborted worker gets to exit after SIGTERM, then after SIGKILL
_ABORT_GRACE_S = 2.0


def _exit_with_parent(parent_pid: int, period_s: float) -> None:
    while os.getppid() == parent_pid:
        time.sleep(period_s)
    os._exit(ORPHAN_EXIT)  # the running trial's .tmp- folder is removed by the next sweep


def init_worker(parent_pid: int | None = None, period_s: float = 0.25) -> None:
    """Initialise a worker process: one BLAS/OpenMP thread and one torch thread; with
    ``parent_pid``, a daemon thread that ends the process once that parent is gone."""
    if parent_pid is not None:
        threading.Thread(
            target=_exit_with_parent, args=(parent_pid, period_s), daemon=True,
            name="online-gpis-parent-watch",
        ).start()
    for var in _THREAD_ENV:
        os.environ[var] = "1"
    try:
        import torch
    except ImportError:  # torch is a core dependency; tolerate its absence in bare workers
        return
    torch.set_num_threads(1)


class Executor:
    """Base class: a context manager that maps ``fn`` over items, yielding as completed.

    Subclasses implement :meth:`imap_unordered`; ``fn`` and the items must be picklable for
    anything but :class:`InProcessExecutor`.
    """

    name: str = "base"
    workers: int = 1

    def imap_unordered(
        self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]]
    ) -> Iterator[Any]:
        """Yield ``fn(*item)`` for every item, in completion order."""
        raise NotImplementedError

    def close(self) -> None:
        """Release workers and connections."""

    def abort(self) -> None:
        """Stop now, dropping running items (called when the ``with`` block raises)."""
        self.close()

    def info(self) -> dict[str, Any]:
        """Plain description for ``sweep.json``."""
        return {"name": self.name, "workers": self.workers}

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class InProcessExecutor(Executor):
    """Runs items one after another in this process, torch limited to one thread meanwhile."""

    name = "local"
    workers = 1

    def imap_unordered(
        self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]]
    ) -> Iterator[Any]:
        try:
            import torch
        except ImportError:
            torch = None  # type: ignore[assignment]
        threads = torch.get_num_threads() if torch is not None else None
        try:
            if torch is not None:
                torch.set_num_threads(1)
            for item in items:
                yield fn(*item)
        finally:
            if torch is not None and threads is not None:
                torch.set_num_threads(threads)


class LocalExecutor(Executor):
    """A pool of ``workers`` spawned processes (:func:`init_worker` in each)."""

    name = "local"

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        self._pool = cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=mp.get_context("spawn"),
            initializer=init_worker,
            initargs=(os.getpid(),),
        )

    def imap_unordered(
        self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]]
    ) -> Iterator[Any]:
        futures = [self._pool.submit(fn, *item) for item in items]
        try:
            for fut in cf.as_completed(futures):
                yield fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def abort(self) -> None:
        # The pool fails the futures of workers it finds dead; CPython 3.11's terminate_broken
        # calls set_exception() also on futures already cancelled, unguarded, and its manager
        # thread dies printing an InvalidStateError traceback: keep that one quiet.
        hook = threading.excepthook

        def quiet(args: threading.ExceptHookArgs) -> None:
            if not issubclass(args.exc_type, cf.InvalidStateError):
                hook(args)

        threading.excepthook = quiet
        try:
            self._terminate()
        finally:
            threading.excepthook = hook

    def _terminate(self) -> None:
        pool = self._pool
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for proc in procs:
            proc.terminate()
        for proc in procs:  # a trial that ignores SIGTERM gets a short grace, then SIGKILL
            proc.join(timeout=_ABORT_GRACE_S)
            if proc.is_alive():
                proc.kill()
                proc.join(timeout=_ABORT_GRACE_S)
        # A worker killed while sending a large result (over one pipe write, ~16 KB) leaves a
        # partial message that the pool's manager thread would wait for forever, since this
        # process holds the write end too; closing that copy turns the wait into end-of-file,
        # which the pool handles as a broken worker. (Private attributes of CPython's
        # ProcessPoolExecutor, looked up defensively.)
        writer = getattr(getattr(pool, "_result_queue", None), "_writer", None)
        if writer is not None:
            writer.close()
        pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor(Executor):
    """Ray tasks of one CPU each.

    Connects with ``ray.init(address=address)``; with ``address=None`` and no Ray already
    initialised in this process, starts a local instance with ``workers`` CPUs. A Ray session
    that was already initialised (e.g. by the caller) is used as is and left running.
    Trial folders are written by the Ray workers, so on a cluster ``out`` must be on a
    shared filesystem.
    """

    name = "ray"

    def __init__(self, workers: int, address: str | None = None) -> None:
        try:
            import ray
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError(
                "executor='ray' needs Ray: pip install 'online-gpis[ray]'"
            ) from e
        self._ray = ray
        self.address = address
        self._owns = False
        if not ray.is_initialized():
            env = {"env_vars": {v: "1" for v in _THREAD_ENV}}
            if address is None:
                ray.init(num_cpus=workers, include_dashboard=False, runtime_env=env)
            else:
                ray.init(address=address, runtime_env=env)
            self._owns = True
        self.workers = int(ray.cluster_resources().get("CPU", workers))
        self._remote = ray.remote(num_cpus=1)(_ray_call)

    def imap_unordered(
        self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]]
    ) -> Iterator[Any]:
        ray = self._ray
        fn_ref = ray.put(fn)
        pending = [self._remote.remote(fn_ref, *item) for item in items]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                yield ray.get(done[0])
        finally:
            for ref in pending:
                ray.cancel(ref)

    def info(self) -> dict[str, Any]:
        return {"name": self.name, "workers": self.workers, "address": self.address}

    def close(self) -> None:
        if self._owns:
            self._ray.shutdown()
            self._owns = False


def _ray_call(fn: Callable[..., Any], *args: Any) -> Any:
    init_worker()
    return fn(*args)


def make_executor(name: str, workers: int = 1, address: str | None = None) -> Executor:
    """Executor by name.

    Args:
        name: ``"local"`` (process pool; in-process when ``workers == 1``) or ``"ray"``.
        workers: processes for ``local``; CPUs of a locally started Ray instance for ``ray``.
        address: Ray cluster address (``"auto"``, ``"ray://host:10001"``); ``ray`` only.
    """
    if name not in EXECUTORS:
        raise ValueError(f"unknown executor {name!r}; known: {list(EXECUTORS)}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if name == "ray":
        return RayExecutor(workers, address)
    if address is not None:
        raise ValueError("address is only meaningful for executor='ray'")
    return InProcessExecutor() if workers == 1 else LocalExecutor(workers)
