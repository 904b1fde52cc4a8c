"""One episode, end to end: config -> env + controller -> closed loop -> a self-describing folder.

A run folder holds::

    config.json    resolved RunConfig, git SHA, library versions, machine
    steps.csv      per control step: state, action, contact, cost terms, GPIS size, timings
    summary.json   success, control steps, wall time, controller time statistics
    gpis.npz       the final GPIS data set and hyperparameters (GPIS methods)
    figure.png     the paper's Fig. 2 style plot (walls, trajectory, learned surface, O + arrows)
"""

from __future__ import annotations

import csv
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from online_gpis.baselines.tampc import TAMPCConfig, tampc_config
from online_gpis.config import ConfigError, apply_overrides, check, to_dict
from online_gpis.control.base import Controller
from online_gpis.control.gpis_mppi import CostConfig, GPISMPPIController
from online_gpis.control.mppi import MPPIConfig
from online_gpis.experiments.sweep import git_sha, versions, write_json
from online_gpis.gpis.model import GPIS, GPISConfig

METHODS = ("gpis", "gpis-no-uncertainty", "mppi", "tampc")
TASK_IDS = ("peg-u", "peg-i", "peg-t", "point")
Method = Literal["gpis", "gpis-no-uncertainty", "mppi", "tampc"]


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines one episode. Build with :func:`default_config`."""

    task: str = "peg-t"
    method: Method = "gpis"
    seed: int = 0
    max_steps: int = 500
    #: a user's layout file replacing the task's own (peg tasks)
    layout: str | None = None
    gpis: GPISConfig = field(default_factory=GPISConfig)
    mppi: MPPIConfig = field(default_factory=MPPIConfig)
    cost: CostConfig = field(default_factory=CostConfig)
    #: the TAMPC baseline's parameters (used by method "tampc")
    tampc: TAMPCConfig = field(default_factory=TAMPCConfig)
    #: torch CPU threads (1 is fastest for these small ops on few cores)
    threads: int = 1
    device: str = "cpu"
    figure: bool = True

    def __post_init__(self) -> None:
        check(self.task in TASK_IDS, f"unknown task {self.task!r}; known: {list(TASK_IDS)}")
        check(self.method in METHODS, f"unknown method {self.method!r}; known: {list(METHODS)}")
        check(self.max_steps >= 1, f"max_steps must be >= 1, got {self.max_steps}")
        check(self.threads >= 1, f"threads must be >= 1, got {self.threads}")


def default_config(task: str, method: str = "gpis", seed: int = 0) -> RunConfig:
    """Table II's parameters for ``task`` and ``method`` (the per-task tuning lives here only)."""
    if task not in TASK_IDS:
        raise ConfigError(f"unknown task {task!r}; known: {list(TASK_IDS)}")
    if method not in METHODS:
        raise ConfigError(f"unknown method {method!r}; known: {list(METHODS)}")
    horizon = {"peg-t": 10, "peg-u": 15, "peg-i": 20, "point": 10}[task]
    delta = {"peg-u": 0.25}.get(task, 1.0)
    zeta = {"peg-u": 0.9}.get(task, 0.85)
    gpis = GPISConfig(nu=1.5, gamma=1.0, delta=delta, d_max=3000, zeta=zeta)
    if task.startswith("peg"):
        # Kernel bounds for the peg (labels in [-1, 1], 3 cm steps, 3 cm thick walls); the paper
        # gives none. Measured (docs/results.md): with a lengthscale floor below ~2 cm the learned
        # walls are isolated blobs that rollouts slip between (Peg-I fails), and an output scale
        # above ~0.5 lets the exploration term (which scales with it) drive outward spirals.
        gpis = replace(
            gpis,
            lengthscale_init=0.06,
            lengthscale_bounds=(0.04, 0.5),
            outputscale_init=0.3,
            outputscale_bounds=(0.05, 0.5),
            noise_bounds=(1e-6, 0.01),
        )
    cost = CostConfig(
        alpha=0.003,
        beta=0.6,
        eta=1.0,
        c=1000.0,
        r_g=0.02,
        use_uncertainty=method == "gpis",
        use_gpis=method in ("gpis", "gpis-no-uncertainty"),
    )
    mppi = MPPIConfig(samples=500, horizon=horizon, lambda_=0.01, noise_sigma=(0.2, 0.2))
    max_steps = 200 if task == "point" else 500
    return RunConfig(
        task=task, method=method, seed=seed, max_steps=max_steps, gpis=gpis, mppi=mppi, cost=cost,
        tampc=tampc_config(task),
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
    return cfg


# ----------------------------------------------------------------------------- task bindings


@dataclass
class TaskBinding:
    """What a controller needs from a task: f, the component map, goals."""

    env: Any
    dynamics: Any
    components: Any
    goals: torch.Tensor  # (g, 3)
    goal_idx: torch.Tensor  # (g,)
    nx: int
    walls_xy: list[np.ndarray]  # polygons (4, 2) for figures


def _position_components(x: torch.Tensor) -> torch.Tensor:
    """(..., nx) -> (..., 1, 3): the R^3 position is the only component (peg, point)."""
    return x[..., :3].unsqueeze(-2)


def bind_task(cfg: RunConfig) -> TaskBinding:
    """Make the env of ``cfg.task`` and its controller-facing pieces."""
    dtype = cfg.mppi.torch_dtype
    if cfg.task == "point":
        from online_gpis.tasks.point import PointConfig, PointEnv, point_nominal_dynamics

        env = PointEnv(PointConfig(max_steps=cfg.max_steps))
        walls = [
            np.array([[w[0], w[2]], [w[1], w[2]], [w[1], w[3]], [w[0], w[3]]])
            for w in env.cfg.walls
        ]
        return TaskBinding(
            env, point_nominal_dynamics(env.cfg.step_m), _position_components,
            torch.zeros(1, 3), torch.tensor([0]), 3, walls,
        )
    from online_gpis.dynamics.peg import load_peg_dynamics
    from online_gpis.tasks.base import make_task

    env = make_task(cfg.task, layout=cfg.layout, max_steps=cfg.max_steps)
    model = load_peg_dynamics().to(device=cfg.device, dtype=dtype).eval()
    walls = [b.corners_xy() for b in env.layout.boxes]
    return TaskBinding(
        env, model.predict, _position_components, torch.zeros(1, 3), torch.tensor([0]), 5, walls
    )


def make_controller(cfg: RunConfig, binding: TaskBinding) -> Controller:
    """The controller of ``cfg.method`` for a bound task (goals set from the env after reset)."""
    if cfg.method == "tampc":
        from online_gpis.baselines.tampc import make_tampc

        return make_tampc(cfg, binding)
    return GPISMPPIController(
        binding.dynamics,
        binding.components,
        binding.goals,
        binding.goal_idx,
        GPIS(cfg.gpis, device=cfg.device),
        nx=binding.nx,
        mppi_cfg=cfg.mppi,
        cost_cfg=cfg.cost,
        device=cfg.device,
    )


# ----------------------------------------------------------------------------- the loop


def run_episode(
    cfg: RunConfig, out_dir: str | Path | None = None, progress: bool = True
) -> dict[str, Any]:
    """Run one episode; write the run folder if ``out_dir`` is given. Returns the summary."""
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)  # noqa: NPY002 - seeds any legacy global-RNG user (e.g. libraries)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_json(
            out / "config.json",
            {"config": to_dict(cfg), "git_sha": git_sha(), "versions": versions(),
             "started": time.strftime("%Y-%m-%dT%H:%M:%S")},
        )
    t_start = time.perf_counter()
    binding = bind_task(cfg)
    env = binding.env
    obs, info = env.reset(seed=cfg.seed)
    binding.goals = torch.as_tensor(env.goal, dtype=torch.float64).reshape(1, 3)
    ctrl = make_controller(cfg, binding)
    dtype = cfg.mppi.torch_dtype
    x = torch.as_tensor(obs, dtype=dtype)
    ctrl.reset(x)
    t0 = time.perf_counter()
    u = ctrl.command(x)
    first_plan_s = time.perf_counter() - t0
    rows: list[dict[str, Any]] = []
    traj = [np.asarray(obs, dtype=np.float64)]
    success = bool(info.get("success", False))
    steps = 0
    ctrl_times: list[float] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.max_steps, desc=f"{cfg.task}/{cfg.method}/s{cfg.seed}", unit="step")
    try:
        while not success and steps < cfg.max_steps:
            t_env = time.perf_counter()
            obs, _, terminated, truncated, info = env.step(u.cpu().numpy().astype(np.float64))
            t_env = time.perf_counter() - t_env
            steps += 1
            x_next = torch.as_tensor(obs, dtype=dtype)
            t_c = time.perf_counter()
            ctrl.observe(x, u, x_next)
            success = bool(info.get("success", terminated))
            u_next = ctrl.command(x_next) if not success else torch.zeros_like(u)
            t_c = time.perf_counter() - t_c
            ctrl_times.append(t_c)
            row = {"t": steps}
            row.update({f"x{i}": float(v) for i, v in enumerate(obs)})
            row.update({f"u{i}": float(v) for i, v in enumerate(u.tolist())})
            row.update(
                in_contact=int(bool(info.get("in_contact", False))),
                distance=float(info.get("distance", np.nan)),
                env_s=t_env,
                controller_s=t_c,
            )
            row.update({k: v for k, v in ctrl.diagnostics.items() if np.isscalar(v)})
            rows.append(row)
            traj.append(np.asarray(obs, dtype=np.float64))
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
    }
    gpis = getattr(ctrl, "gpis", None)
    if gpis is not None and len(gpis) > 0:
        summary.update(gpis_size=len(gpis), lengthscale=gpis.lengthscale,
                       outputscale=gpis.outputscale, noise=gpis.noise)
    if out is not None:
        if rows:
            keys = list(dict.fromkeys(k for r in rows for k in r))
            with (out / "steps.csv").open("w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=keys)
                w.writeheader()
                w.writerows(rows)
        if gpis is not None and len(gpis) > 0:
            gpis.save_npz(str(out / "gpis.npz"))
        if cfg.figure:
            from online_gpis.experiments.figures import plot_episode

            plot_episode(
                out / "figure.png", np.stack(traj), binding.walls_xy,
                goal=binding.goals[0].numpy(), gpis=gpis if gpis is not None and len(gpis) else None,
                title=f"{cfg.task} / {cfg.method} / seed {cfg.seed}: "
                f"{'success' if success else 'failure'} in {steps} steps",
                use_uncertainty=cfg.cost.use_uncertainty,
            )
            summary["figure"] = "figure.png"
        write_json(out / "summary.json", summary)
    close = getattr(env, "close", None)
    if close is not None:
        close()
    return summary


def run_trial(spec: Any, out_dir: Path) -> dict[str, Any]:
    """Sweep entry point: ``spec`` has task, method, seed and overrides."""
    cfg = make_config(spec.task, spec.method, spec.seed, tuple(getattr(spec, "overrides", ())))
    return run_episode(cfg, out_dir, progress=False)
