"""One episode, end to end: config -> env + controller -> closed loop -> a self-describing folder.

A run folder holds::

    config.json    resolved RunConfig, git SHA, library versions, machine
    steps.csv      per control step: state, action, contact, cost terms, GPIS size, timings
                   (while the episode runs: steps.live.jsonl, one JSON record per step)
    summary.json   success, control steps, wall time, controller time statistics; written last,
                   with the size and SHA-256 of the other record files and its own checksum
    gpis.npz       the final GPIS data set and hyperparameters (GPIS methods)
    figure.png     the paper's Fig. 2 style plot (walls, trajectory, learned surface, O + arrows)
    layout/<file>  a copy of the ``--layout`` file (its path and SHA-256 in config.json)
    status.json    only while the episode runs, or after it stopped without finishing:
                   ``{"status": "incomplete" | "error", "reason": ...}`` (and error.txt)

The folder appears only once the episode has started (inputs valid, first plan made); a folder
given as :class:`NewRunFolder` is created exclusively (``-2``, ``-3``... when the name is taken).
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import time
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from online_gpis.baselines.partial_sdf import PartialSDFConfig
from online_gpis.baselines.tampc import TAMPCConfig
from online_gpis.config import NEUTRAL, ConfigError, apply_overrides, check, to_dict
from online_gpis.control.base import Controller
from online_gpis.control.gpis_mppi import CostConfig
from online_gpis.control.mppi import MPPIConfig
from online_gpis.experiments.provenance import git_sha, versions
from online_gpis.experiments.recording import RecordingConfig
from online_gpis.experiments.records import STATUS_NAME, file_manifest, make_dir, write_json, write_summary
from online_gpis.experiments.watch import EpisodeWatch, check_recording
from online_gpis.gpis.model import GPISConfig
from online_gpis.gpis.recovery import SurfaceConfig
from online_gpis.methods import METHODS
from online_gpis.settings import task_defaults
from online_gpis.sim_checks import check_finite, watch_env
from online_gpis.tasks.base import EpisodeRecord, TaskBinding
from online_gpis.tasks.registry import runnable_tasks, task_room
from online_gpis.tracking.registry import ESTIMATORS, estimator_runs_on, make_estimator
from online_gpis.tracking.rope_estimator import RopeTrackingConfig


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines one episode. Build with :func:`default_config`."""

    task: str = "peg-t"
    method: str = "gpis"
    seed: int = 0
    max_steps: int = 500
    #: a user's layout file replacing the task's own (tasks that take layouts: the peg tasks)
    layout: str | None = None
    gpis: GPISConfig = field(default_factory=GPISConfig)
    mppi: MPPIConfig = field(default_factory=MPPIConfig)
    cost: CostConfig = field(default_factory=CostConfig)
    #: the TAMPC baseline's parameters (used by method "tampc")
    tampc: TAMPCConfig = field(default_factory=TAMPCConfig)
    #: the partial-view SDF baseline's field (used by method "partial-sdf")
    partial_sdf: PartialSDFConfig = field(default_factory=PartialSDFConfig)
    #: the task's env options (plain values; the task validates them: ``--set env.<key>=...``)
    env: dict[str, Any] = field(default_factory=dict)
    #: the state source between env and controller (``online_gpis.tracking.ESTIMATORS``)
    estimator: str = "true"
    #: the CDCPD2 rope tracker's settings (estimator "cdcpd"; ``--set cdcpd.tracker.zeta=...``)
    cdcpd: RopeTrackingConfig = field(default_factory=RopeTrackingConfig)
    #: the control the controller's ``observe()`` is told a step executed (the labels of eq. 2
    #: and every use TAMPC makes of the observed step; docs/rope_task.md): "commanded", the
    #: paper's, or "applied", what the robot executed after its kinematic limits where the task
    #: reports it (the rope: the workspace box and the IK; ``TaskBinding.applied_action``)
    observe_action: Literal["commanded", "applied"] = "commanded"
    # --- settings marked NEUTRAL change how a run is recorded or where it runs, not what happens
    #: torch CPU threads (1 is fastest for these small ops on few cores)
    threads: int = field(default=1, metadata=NEUTRAL)
    device: str = field(default="cpu", metadata=NEUTRAL)
    figure: bool = field(default=True, metadata=NEUTRAL)
    #: write media/episode.mp4 (tasks that can render; costs a render per step)
    video: bool = field(default=False, metadata=NEUTRAL)
    #: surface recovery against the task's true obstacles (summary.json "surface")
    surface: SurfaceConfig = field(default_factory=SurfaceConfig, metadata=NEUTRAL)
    #: "rerun": write episode.rrd (pip install online-gpis[viz]); always "none" in sweeps
    record: Literal["none", "rerun"] = field(default="none", metadata=NEUTRAL)
    recording: RecordingConfig = field(default_factory=RecordingConfig, metadata=NEUTRAL)

    def __post_init__(self) -> None:
        check(self.task in runnable_tasks(), f"unknown task {self.task!r}; known: {list(runnable_tasks())}")
        check(self.method in METHODS, f"unknown method {self.method!r}; known: {list(METHODS)}")
        check(
            self.estimator in ESTIMATORS,
            f"unknown estimator {self.estimator!r}; known: {list(ESTIMATORS)}",
        )
        check(self.observe_action in ("commanded", "applied"),
              f"observe_action must be 'commanded' or 'applied', got {self.observe_action!r}")
        check(self.max_steps >= 1, f"max_steps must be >= 1, got {self.max_steps}")
        check(self.threads >= 1, f"threads must be >= 1, got {self.threads}")
        check(0 <= self.seed < 2**32, f"seed must be in [0, 2**32), got {self.seed}")
        check_device_name(self.device)
        check_recording(self.record)


#: device types a run may name (the controllers' tensors live there)
DEVICE_TYPES = ("cpu", "cuda", "mps")


def check_device_name(device: str) -> torch.device:
    """``device`` parsed by ``torch.device``, one of :data:`DEVICE_TYPES`; else ConfigError."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        dev = None
    if dev is None or dev.type not in DEVICE_TYPES:
        raise ConfigError(
            f"device: {device!r} is not a device name; use cpu, cuda, cuda:<index> or mps"
        )
    return dev


def check_device(device: str) -> torch.device:
    """:func:`check_device_name`, and the device exists on this machine; else ConfigError."""
    dev = check_device_name(device)
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"device: {device!r}, but CUDA is not available on this machine")
        n = torch.cuda.device_count()
        if dev.index is not None and dev.index >= n:
            raise ConfigError(
                f"device: {device!r}, but this machine has {n} CUDA device(s) (cuda:0..cuda:{n - 1})"
            )
    elif dev.type == "mps" and not torch.backends.mps.is_available():
        raise ConfigError(f"device: {device!r}, but MPS is not available on this machine")
    return dev


def run_name(cfg: RunConfig) -> str:
    """What a run is named after (its folder, progress bar, ``summary["layout"]``): the stem of
    its layout file where it has one (``--layout FILE``), else its task id."""
    return Path(cfg.layout).stem if cfg.layout is not None else cfg.task


def step_states(rows: list[dict[str, str]], nx: int, prefix: str = "x") -> np.ndarray:
    """(T, nx) float64 states from ``steps.csv`` rows: ``prefix`` "x" the true state after each
    step, "xe" the estimate the controller saw (rows from ``csv.DictReader``)."""
    return np.array([[float(r[f"{prefix}{i}"]) for i in range(nx)] for r in rows],
                    dtype=np.float64).reshape(len(rows), nx)


def task_ids() -> tuple[str, ...]:
    """The runnable tasks (from the task registry)."""
    return runnable_tasks()


def default_config(task: str, method: str = "gpis", seed: int = 0) -> RunConfig:
    """The settings of (task, method) (:func:`online_gpis.settings.task_defaults`: the task's
    Table II column and the method's tuning there) with the method's switches."""
    if task not in runnable_tasks():
        raise ConfigError(f"unknown task {task!r}; known: {list(runnable_tasks())}")
    if method not in METHODS:
        raise ConfigError(f"unknown method {method!r}; known: {list(METHODS)}")
    d = task_defaults(task, method)
    cost = replace(d.cost, **METHODS[method].cost_switches)
    return RunConfig(
        task=task, method=method, seed=seed, max_steps=d.max_steps, gpis=d.gpis, mppi=d.mppi,
        cost=cost, tampc=d.tampc, env=dict(d.env), estimator=d.estimator,
    )


def make_config(
    task: str, method: str = "gpis", seed: int = 0, overrides: list[str] | tuple[str, ...] = ()
) -> RunConfig:
    """:func:`default_config` with dotted overrides (``"mppi.horizon=25"``)."""
    for o in overrides:
        if o.split("=", 1)[0].strip() in ("task", "method", "seed"):
            raise ConfigError(f"override {o!r}: choose task, method and seed with their own options")
    cfg = default_config(task, method, seed)
    if overrides:
        cfg = apply_overrides(cfg, list(overrides))
    # a method's identity is its registry entry: the cost switches that define it cannot be set
    for key, value in METHODS[method].cost_switches.items():
        if getattr(cfg.cost, key) != value:
            raise ConfigError(
                f"cost.{key}={getattr(cfg.cost, key)} contradicts method {method!r} (which fixes "
                f"cost.{key}={value}); choose the method instead (known: {list(METHODS)})"
            )
    room = task_room(task)
    if cfg.layout is not None and not task_defaults(task, method).layouts:
        raise ConfigError(f"task {task!r} takes no layout files (got layout={cfg.layout!r})")
    validate = getattr(room, "validate", None)
    if validate is not None:  # the task's own options (env), before anything runs or is written
        validate(cfg)
    # the state sources the task can feed (the estimator registry's ESTIMATOR_TASKS)
    if not estimator_runs_on(cfg.estimator, task):
        takes = [e for e in ESTIMATORS if estimator_runs_on(e, task)]
        raise ConfigError(f"estimator {cfg.estimator!r} does not run on task {task!r}; it takes {takes}")
    return cfg


def bind_task(cfg: RunConfig) -> TaskBinding:
    """Make the env of ``cfg.task`` and its controller-facing pieces (the task's room)."""
    return task_room(cfg.task).bind(cfg)


def make_controller(cfg: RunConfig, binding: TaskBinding) -> Controller:
    """The controller of ``cfg.method`` for a bound task (after the env's reset: goals known)."""
    return METHODS[cfg.method].make(cfg, binding)


def check_binding(cfg: RunConfig, binding: TaskBinding) -> None:
    """What a bound task must offer the run's options: a video image (``video``) and action
    bounds that contain the controller's (``mppi.u_min``/``u_max``: outside them the env would
    clip what steps.csv records). Raises ConfigError naming the option."""
    if cfg.video and binding.snapshot is None:
        raise ConfigError(f"video: task {cfg.task!r} cannot render a video (it has no camera view)")
    if cfg.observe_action == "applied" and binding.applied_action is None:
        raise ConfigError(f"observe_action='applied': task {cfg.task!r} does not report the control "
                          "it applied (it executes its commands as given); use 'commanded'")
    space = getattr(binding.env, "action_space", None)
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    if low is None or high is None:
        return
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    u_min, u_max = np.asarray(cfg.mppi.u_min), np.asarray(cfg.mppi.u_max)
    if u_min.shape != low.shape:
        raise ConfigError(
            f"mppi.u_min/u_max have {u_min.size} entries, task {cfg.task!r} has {low.size} controls"
        )
    tol = 1e-9 * np.maximum(1.0, np.abs(high))
    if (u_max > high + tol).any() or (u_min < low - tol).any():
        raise ConfigError(
            f"mppi.u_min {list(cfg.mppi.u_min)} / u_max {list(cfg.mppi.u_max)} reach outside the "
            f"env's action bounds {low.tolist()} / {high.tolist()} (it would clip the actions)"
        )


def check_run(cfg: RunConfig, devices: bool = True) -> None:
    """Build what an episode of ``cfg`` starts with and throw it away: the device (``devices``:
    that it exists here), the task (its layout file and env options), a reset, the state estimator
    and the controller. Writes nothing.

    Raises:
        ConfigError: naming the problem (other exceptions are wrapped, their type named).
    """
    if devices:
        check_device(cfg.device)
    binding = None
    try:
        binding = bind_task(cfg)
        check_binding(cfg, binding)
        binding.env.reset(seed=cfg.seed)
        make_estimator(cfg.estimator, cfg, binding)
        make_controller(cfg, binding)
    except ConfigError:
        raise
    except Exception as e:  # noqa: BLE001 - one line for the user, before anything runs
        raise ConfigError(f"cannot start: {type(e).__name__}: {e}") from e
    finally:
        close = getattr(getattr(binding, "env", None), "close", None)
        if close is not None:
            close()


def validate_trials(specs: Any, devices: bool = True) -> None:
    """Check a sweep's grid before any trial starts: every trial's config through
    :func:`make_config` (its seed, the task's options), and every distinct (task, method,
    overrides) through :func:`check_run`. ``specs``: objects with ``task``, ``method``, ``seed``
    and ``overrides`` (``TrialSpec``). Raises ConfigError naming the cell."""
    seen: set[tuple[str, str, tuple[str, ...]]] = set()
    for spec in specs:
        cell = (spec.task, spec.method, tuple(getattr(spec, "overrides", ())))
        where = f"{spec.task}/{spec.method}"
        try:
            cfg = make_config(spec.task, spec.method, spec.seed, cell[2])
            if cell not in seen:
                check_run(cfg, devices=devices)
        except ValueError as e:  # ConfigError, and a room's ValueError
            raise ConfigError(f"{where}: {e}") from None
        seen.add(cell)


# ----------------------------------------------------------------------------- the loop


def _scalars(info: dict[str, Any], skip: tuple[str, ...]) -> dict[str, Any]:
    """The env info's plain scalars (bools as 0/1), for the per-step records."""
    out: dict[str, Any] = {}
    for k, v in info.items():
        if k in skip or not np.isscalar(v) or isinstance(v, str):
            continue
        out[f"info_{k}"] = int(v) if isinstance(v, bool | np.bool_) else v
    return out


class NewRunFolder:
    """A run folder to create under ``parent`` once the run starts writing: ``parent/name``, or
    ``name-2``, ``name-3``... when that exists. Each is created exclusively, so two runs started
    in the same second never share a folder. ``path`` is the folder once created."""

    def __init__(self, parent: str | Path, name: str) -> None:
        self.parent, self.name = Path(parent), name
        self.path: Path | None = None

    def create(self) -> Path:
        """Create the folder (ConfigError naming the path if it cannot be); return it."""
        make_dir(self.parent, "run folder")
        for i in range(1, 10_000):
            p = self.parent / (self.name if i == 1 else f"{self.name}-{i}")
            try:
                p.mkdir()
            except FileExistsError:
                continue
            except OSError as e:
                raise ConfigError(f"cannot create run folder {p}: {e.strerror or e}") from None
            self.path = p
            return p
        raise ConfigError(f"cannot create run folder {self.parent / self.name}: every suffix is taken")


#: the folder of a run folder that holds its copy of the ``--layout`` file
LAYOUT_COPY_DIR = "layout"


def copy_layout(cfg: RunConfig, folder: Path) -> dict[str, Any] | None:
    """Copy the run's ``--layout`` file (where it is a file, not a shipped or generated name)
    into ``folder/layout/``; return its record for config.json (path as given, the copy, size,
    SHA-256), else ``None``."""
    if cfg.layout is None or not Path(cfg.layout).is_file():
        return None
    src = Path(cfg.layout)
    data = src.read_bytes()
    dest = folder / LAYOUT_COPY_DIR / src.name
    dest.parent.mkdir(exist_ok=True)
    dest.write_bytes(data)
    return {
        "path": str(cfg.layout), "resolved": str(src.resolve()),
        "copy": dest.relative_to(folder).as_posix(), "bytes": len(data),
        "sha256": hashlib.sha256(data).hexdigest(),
    }


def _claim(folder: Path, started: str) -> None:
    """Mark ``folder`` as this run's (status.json, created exclusively) and incomplete until the
    summary is written; refuse a folder that holds another run."""
    if (folder / "config.json").exists():
        raise ConfigError(f"{folder} already holds a run (config.json); give a new folder")
    try:
        with (folder / STATUS_NAME).open("x") as f:
            json.dump({"status": "incomplete", "reason": "running (or killed)", "pid": os.getpid(),
                       "started": started}, f)
    except FileExistsError:
        raise ConfigError(f"{folder} already holds a run ({STATUS_NAME}); give a new folder") from None


def _stopped_reason(e: BaseException) -> tuple[str, str]:
    """(status, reason) of a run stopped by ``e``."""
    if isinstance(e, KeyboardInterrupt):
        return "incomplete", "interrupted (Ctrl-C / SIGINT)"
    if isinstance(e, SystemExit):
        code = e.code if isinstance(e.code, int) else 1
        return "incomplete", f"stopped (signal {code - 128})" if code > 128 else f"stopped (exit {code})"
    return "error", f"{type(e).__name__}: {e}"


def mark_stopped(folder: Path, e: BaseException) -> str:
    """Record in ``folder`` why the run stopped (status.json, and error.txt for an error);
    return the status. A failure to write (a full disk) leaves the marker of the start."""
    status, reason = _stopped_reason(e)
    try:
        if status == "error":
            (folder / "error.txt").write_text(
                "".join(traceback.format_exception(type(e), e, e.__traceback__))
            )
        write_json(folder / STATUS_NAME, {"status": status, "reason": reason, "pid": os.getpid()})
    except OSError:
        pass
    return status


def run_episode(
    cfg: RunConfig, out_dir: str | Path | NewRunFolder | None = None, progress: bool = True
) -> dict[str, Any]:
    """Run one episode; write the run folder if ``out_dir`` is given. Returns the summary.

    Per step: the env steps, the task senses (its camera frame and the robot's proprioception,
    :meth:`TaskBinding.sense`), the state estimator turns that (and, in the ground-truth mode
    only, the true state) into the controller's estimate, the controller
    learns from the transition of estimates (``observe``) and plans the next control. A
    non-finite action, state or estimate, or a simulator that reports instability (MuJoCo's
    warnings), ends the episode with :class:`~online_gpis.sim_checks.UnstableSimulation`.

    The run folder is created, and ``config.json`` written, only once the episode has started:
    the device exists, the task is bound (layout file, env options), the env reset, the
    estimator and controller built and the first plan made. Bad input writes nothing (a
    ConfigError; other failures to start are wrapped in one, their type named). A run stopped
    after that (an error, Ctrl-C, SIGTERM turned into SystemExit, a full disk) leaves its
    folder marked in ``status.json`` (:func:`mark_stopped`) and re-raises.

    Args:
        out_dir: the run folder (made if missing; must not hold another run), or a
            :class:`NewRunFolder` to create exclusively.
    """
    check_device(cfg.device)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)  # noqa: NPY002 - seeds any legacy global-RNG user (e.g. libraries)
    started = time.strftime("%Y-%m-%dT%H:%M:%S")
    meta = {"git_sha": git_sha(), "versions": versions()} if out_dir is not None else {}
    t_start = time.perf_counter()
    binding = _starting(lambda: bind_task(cfg))
    env = binding.env
    created: list[Path] = []

    def write_config() -> Path | None:
        if out_dir is None:
            return None
        if isinstance(out_dir, NewRunFolder):
            out = out_dir.create()
        else:
            out = Path(out_dir)
            make_dir(out, "run folder")
        _claim(out, started)
        created.append(out)
        record = {"config": to_dict(cfg), **meta, "started": started}
        layout = copy_layout(cfg, out)
        if layout is not None:
            record["layout_file"] = layout
        write_json(out / "config.json", record)
        return out

    try:
        return _run_bound(cfg, binding, None, progress, t_start, write_config)
    except BaseException as e:
        if created:
            if isinstance(e, OSError) and not e.filename:  # e.g. "[Errno 27] File too large"
                e.filename = str(created[0])
            mark_stopped(created[0], e)
        raise
    finally:
        close = getattr(env, "close", None)
        if close is not None:
            close()


def _starting(fn: Any) -> Any:
    """``fn()``; an exception other than ConfigError becomes one ("cannot start: ...")."""
    try:
        return fn()
    except ConfigError:
        raise
    except Exception as e:  # noqa: BLE001 - one line for the user, before anything is written
        raise ConfigError(f"cannot start: {type(e).__name__}: {e}") from e


def _run_bound(
    cfg: RunConfig,
    binding: TaskBinding,
    out: Path | None,
    progress: bool,
    t_start: float,
    write_config: Any = None,
) -> dict[str, Any]:
    env = binding.env
    physics = watch_env(env)  # the simulator's own instability warnings (MuJoCo: the rope)

    def start() -> tuple[Any, ...]:
        check_binding(cfg, binding)
        obs, info = env.reset(seed=cfg.seed)
        check_finite("the env's state after its reset", obs)
        if physics is not None:
            physics.check(0)  # unstable already while the env settled
        goals = binding.goals()
        estimator = make_estimator(cfg.estimator, cfg, binding)
        sensors = binding.sense(info)
        frame = sensors.frame
        est = estimator.reset(obs, sensors)
        ctrl = make_controller(cfg, binding)
        x = torch.as_tensor(est, dtype=cfg.mppi.torch_dtype)
        ctrl.reset(x)
        t0 = time.perf_counter()
        u = ctrl.command(x)
        return obs, info, goals, estimator, frame, est, ctrl, x, u, time.perf_counter() - t0

    # bad input (a task option, the estimator, the first plan) fails here, before any file
    obs, info, goals, estimator, frame, est, ctrl, x, u, first_plan_s = _starting(start)
    if write_config is not None:  # the episode has started: now the run folder may appear
        out = write_config()
    # per-step records as they happen (JSON lines); steps.csv is written whole at the end
    live = (out / "steps.live.jsonl").open("w") if out is not None else None
    dtype = cfg.mppi.torch_dtype
    watch = EpisodeWatch(cfg, binding, ctrl, out)  # reads only: surface metric, recording
    watch.start(np.asarray(obs, dtype=np.float64), np.asarray(est, dtype=np.float64), frame)
    rows: list[dict[str, Any]] = []
    traj = [np.asarray(obs, dtype=np.float64)]
    ests = [np.asarray(est, dtype=np.float64)]
    video = [] if cfg.video and out is not None and binding.snapshot is not None else None
    if video is not None:
        video.append(binding.snapshot(env))
    success = bool(info.get("success", False))
    steps = 0
    ctrl_times: list[float] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.max_steps, desc=f"{run_name(cfg)}/{cfg.method}/s{cfg.seed}", unit="step")
    try:
        while not success and steps < cfg.max_steps:
            action = u.cpu().numpy().astype(np.float64)
            check_finite("the controller's action", action, steps + 1)
            t_env = time.perf_counter()
            obs, _, terminated, truncated, info = env.step(action)
            t_env = time.perf_counter() - t_env
            steps += 1
            check_finite("the env's state", obs, steps)
            if physics is not None:
                physics.check(steps)
            t_r = time.perf_counter()
            sensors = binding.sense(info)
            frame = sensors.frame
            t_r = time.perf_counter() - t_r
            t_e = time.perf_counter()
            est = estimator.update(sensors, obs if estimator.reads_true_state else None)
            t_e = time.perf_counter() - t_e
            check_finite("the state estimate", est, steps)
            x_next = torch.as_tensor(est, dtype=dtype)
            t_c = time.perf_counter()
            # the control the controller is told of: the command, or what the robot executed
            # (observe_action "applied"; check_binding: the task reports it)
            u_told = (torch.as_tensor(binding.applied_action(info)).to(u)
                      if cfg.observe_action == "applied" else u)
            ctrl.observe(x, u_told, x_next, frame)
            success = bool(info.get("success", terminated))
            u_next = ctrl.command(x_next) if not success else torch.zeros_like(u)
            t_c = time.perf_counter() - t_c
            ctrl_times.append(t_c)
            row = {"t": steps}
            row.update({f"x{i}": float(v) for i, v in enumerate(obs)})
            row.update({f"u{i}": float(v) for i, v in enumerate(u.tolist())})
            if u_told is not u:  # the executed control the controller was told of
                row.update({f"ua{i}": float(v) for i, v in enumerate(u_told.tolist())})
            row.update(
                in_contact=int(bool(info.get("in_contact", False))),
                distance=float(info.get("distance", np.nan)),
                success=int(success),
                env_s=t_env,
                controller_s=t_c,
            )
            row.update({k: v for k, v in ctrl.diagnostics.items() if np.isscalar(v)})
            row.update({f"xe{i}": float(v) for i, v in enumerate(est)})
            row.update(render_s=t_r, estimator_s=t_e)
            row.update({f"est_{k}": v for k, v in estimator.diagnostics.items() if np.isscalar(v)})
            row.update(_scalars(info, ("success", "in_contact", "distance")))
            # an env's own wall-clock split of its step (``env.timings``, seconds), if it has one
            row.update({f"env_{k}": float(v) for k, v in (getattr(env, "timings", None) or {}).items()})
            row.update(watch.step(steps, [*traj, np.asarray(obs, dtype=np.float64)],
                                  [*(r["in_contact"] for r in rows), row["in_contact"]],
                                  np.asarray(est, dtype=np.float64), frame, row))
            rows.append(row)
            if live is not None:  # progress a person (or a killed run's post-mortem) can read
                live.write(json.dumps(row, default=float) + "\n")
                live.flush()
            traj.append(np.asarray(obs, dtype=np.float64))
            ests.append(np.asarray(est, dtype=np.float64))
            if video is not None:
                video.append(binding.snapshot(env))
            x, u = x_next, u_next
            if bar is not None:
                bar.update(1)
                bar.set_postfix(d=f"{row['distance']:.3f}", N=row.get("gpis_size", 0))
            if truncated and not success:
                break
    finally:
        if bar is not None:
            bar.close()
    wall_s = time.perf_counter() - t_start
    ct = np.array(ctrl_times) if ctrl_times else np.array([first_plan_s])
    summary = {
        "task": cfg.task,
        "method": cfg.method,
        "seed": cfg.seed,
        "success": success,
        "steps": steps,
        "wall_s": wall_s,
        "controller_median_s": float(np.median(ct)),
        "controller_mean_s": float(ct.mean()),
        "controller_p90_s": float(np.percentile(ct, 90)),
        "env_mean_s": float(np.mean([r["env_s"] for r in rows])) if rows else 0.0,
        "contacts": int(sum(r["in_contact"] for r in rows)),
        "final_distance": float(rows[-1]["distance"]) if rows else float("nan"),
        "estimator": cfg.estimator,
    }
    if cfg.layout is not None:  # the layout the run is named after: file stem, path as given
        summary["layout"] = {"name": run_name(cfg), "path": str(cfg.layout)}
    gpis = getattr(ctrl, "gpis", None)
    has_gpis = gpis is not None and len(gpis) > 0
    if has_gpis:
        summary.update(gpis_size=len(gpis), lengthscale=gpis.lengthscale,
                       outputscale=gpis.outputscale, noise=gpis.noise)
    summary.update(watch.finish(np.stack(traj), [r["in_contact"] for r in rows], has_gpis))
    if live is not None:
        live.close()
        (out / "steps.live.jsonl").unlink()
    if out is not None:
        if rows:
            keys = list(dict.fromkeys(k for r in rows for k in r))
            with (out / "steps.csv").open("w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=keys)
                w.writeheader()
                w.writerows(rows)
        if has_gpis:
            gpis.save_npz(str(out / "gpis.npz"))
        if video is not None and len(video) > 1:
            from online_gpis.experiments.media import write_video

            summary["video"] = str(write_video(out / "media" / "episode.mp4", video).relative_to(out))
        if cfg.figure:
            record = EpisodeRecord(
                cfg, binding, np.stack(traj), np.stack(ests), goals.numpy(),
                gpis if has_gpis else None, success, steps,
            )
            paths = task_room(cfg.task).plot_episode(out / "figure.png", record)
            summary["figure"] = Path(paths[0]).name
            summary["figures"] = [str(Path(p).relative_to(out)) for p in paths]
        (out / STATUS_NAME).unlink(missing_ok=True)  # finished: summary.json says so from here
        summary["files"] = file_manifest(out)  # lets the folder check itself (table.load_trial)
        summary = write_summary(out / "summary.json", summary)
    return summary


class EpisodeTrials:
    """The sweeps' trial runner (an :class:`~online_gpis.experiments.sweep.TrialRunner`): one
    episode per trial, its config from the trial's task, method, seed and overrides, with no
    recording; the whole grid is checked by :func:`validate_trials` before anything starts.
    Calling it is :meth:`run`."""

    def run(self, spec: Any, out_dir: Path) -> dict[str, Any]:
        cfg = make_config(spec.task, spec.method, spec.seed, tuple(getattr(spec, "overrides", ())))
        return run_episode(replace(cfg, record="none"), out_dir, progress=False)  # sweeps never record

    def validate(self, trials: Any, devices: bool = True) -> None:
        validate_trials(trials, devices=devices)

    def __call__(self, spec: Any, out_dir: Path) -> dict[str, Any]:
        return self.run(spec, out_dir)


#: the sweeps' default (``DEFAULT_TRIAL_FN``; the name their records carry)
run_trial = EpisodeTrials()
