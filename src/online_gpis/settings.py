"""The settings of every (task, method) pair, in one table: the paper's Table II and the baselines'
tuning per task.

>>> d = task_defaults("rope", "partial-sdf")      # a TaskDefaults: gpis, mppi, cost, tampc, ...
>>> d.mppi.samples, d.mppi.horizon
(3000, 150)

The tasks' rooms (:mod:`online_gpis.tasks`) hold task facts only: the env and its options, the
nominal dynamics, the state's components, the camera. What a method runs with on a task is here,
as MuJoCo Playground keeps its per-environment parameters apart from the environments:
:data:`SETTINGS` maps each task id to a function ``(task, method) -> TaskDefaults``, and the
method registry's switches (:mod:`online_gpis.methods`) are applied over it by
:func:`online_gpis.experiments.run.default_config`. A new task adds one entry here
(``docs/extending.md``). Every value below can be overridden per run with ``--set`` and is
recorded in the run's ``config.json``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from online_gpis.baselines.tampc import TAMPCConfig
from online_gpis.config import ConfigError, to_dict
from online_gpis.control.gpis_mppi import CostConfig
from online_gpis.control.mppi import MPPIConfig
from online_gpis.gpis.model import GPISConfig
from online_gpis.tasks.rope.config import RopeConfig


@dataclass(frozen=True)
class TaskDefaults:
    """What one method runs with on one task (the task's column of the paper's Table II, with the
    method's tuning there).

    Attributes:
        gpis, mppi, cost, tampc: component configs.
        max_steps: control-step budget.
        env: the env's options as plain values (``--set env.<key>=...`` overrides them; the room
            validates them when it builds the env).
        estimator: the default state source (a name in ``online_gpis.tracking.ESTIMATORS``).
        layouts: whether the task takes ``--layout`` files.
    """

    gpis: GPISConfig
    mppi: MPPIConfig
    cost: CostConfig
    tampc: TAMPCConfig
    max_steps: int = 500
    env: dict[str, Any] = field(default_factory=dict)
    estimator: str = "true"
    layouts: bool = False


# ----------------------------------------------------------------------------- the peg tasks

#: Table II: MPPI horizon per peg task (T: 10, U: 15, I: 20), delta (U: .25) and zeta (U: .9)
PEG_HORIZON = {"peg-t": 10, "peg-u": 15, "peg-i": 20}
PEG_DELTA = {"peg-u": 0.25}
PEG_ZETA = {"peg-u": 0.9}
#: TAMPC's per-task numbers (docs/tampc.md): Peg-U's longer speed window, Peg-I's trap decay
PEG_TAMPC = {"peg-u": {"speed_window": 15}, "peg-i": {"trap_weight_decay": 0.95}}
#: the Table II column the generated boards of ``peg-random`` run with (their bars are as long
#: as Peg-I's)
PEG_RANDOM_COLUMN = "peg-i"


def peg_gpis_config(task: str) -> GPISConfig:
    """Table II's peg GPIS column, with the kernel bounds the paper does not give."""
    gpis = GPISConfig(nu=1.5, gamma=1.0, delta=PEG_DELTA.get(task, 1.0), d_max=3000,
                      zeta=PEG_ZETA.get(task, 0.85))
    # Kernel bounds for the peg (labels in [-1, 1], 3 cm steps, 3 cm thick walls); the paper
    # gives none. Measured (docs/results.md): with a lengthscale floor below ~2 cm the learned
    # walls are isolated blobs that rollouts slip between (Peg-I fails), and an output scale
    # above ~0.5 lets the exploration term (which scales with it) drive outward spirals.
    return replace(
        gpis,
        lengthscale_init=0.06,
        lengthscale_bounds=(0.04, 0.5),
        outputscale_init=0.3,
        outputscale_bounds=(0.05, 0.5),
        noise_bounds=(1e-6, 0.01),
    )


def peg_defaults(task: str, method: str) -> TaskDefaults:
    """Table II, peg column, for ``task`` in peg-u / peg-i / peg-t."""
    if task not in PEG_HORIZON:
        raise ValueError(f"the peg settings have no task {task!r}; known: {sorted(PEG_HORIZON)}")
    _needs_no_camera(task, method)
    return TaskDefaults(
        gpis=peg_gpis_config(task),
        mppi=MPPIConfig(samples=500, horizon=PEG_HORIZON[task], lambda_=0.01, noise_sigma=(0.2, 0.2)),
        cost=CostConfig(alpha=0.003, beta=0.6, eta=1.0, c=1000.0, r_g=0.02),
        tampc=TAMPCConfig(**PEG_TAMPC.get(task, {})),
        max_steps=500,
        layouts=True,
    )


def peg_random_defaults(task: str, method: str) -> TaskDefaults:
    """Peg-I's column, with the env option ``layout_seed`` (``None``: the run's seed)."""
    _needs_no_camera(task, method)
    return replace(peg_defaults(PEG_RANDOM_COLUMN, method), env={"layout_seed": None})


# ----------------------------------------------------------------------------- the rope

#: the methods of the rope's rows of Table I, and plain MPPI
ROPE_METHODS = ("gpis", "gpis-no-uncertainty", "mppi", "tampc", "partial-sdf")


def rope_gpis_config() -> GPISConfig:
    """Table II's rope GPIS column, with the kernel bounds the paper does not give.

    Kernel bounds: links are 4 cm apart and the hook's arm 3 cm thick. Measured (seed 0, first 60
    steps): left free, the refit drifts to a lengthscale of 0.28 m and an output scale of 0.10
    (most labels are 1 on a +1 prior, so a smooth, quiet field explains them best), too smooth to
    hold a 3 cm arm: no rollout point ever reached mu + Z sigma <= 0 and J_e shrank with the
    output scale. So the lengthscale stays within [2, 10] cm and the output scale within
    [0.2, 2] (labels span [-1, 1] about a +1 / -1 prior).
    """
    return GPISConfig(
        nu=0.5, gamma=1.5, delta=1.0, d_max=3000, zeta=0.75, r_c=0.01,
        # the links' radius, for --set gpis.contact_from=surface (the rope's radius)
        component_radius=RopeConfig().rope_radius_m,
        prior="voxel", voxel_size=0.02,
        lengthscale_init=0.05, lengthscale_bounds=(0.02, 0.10),
        outputscale_init=0.5, outputscale_bounds=(0.2, 2.0),
        noise_init=1e-3, noise_bounds=(1e-6, 0.05),
        # rope-scale speed (docs/gpis.md): decisions (J_c's set, O) stay exact; the refit's
        # gradient comes from a random 750-point subset (an approximation of the steering only)
        mean_precision="float32", screen="bounds", local_points=64, fit_subset=750,
        kernel_rows="compiled",
    )


def rope_tampc_config(env: RopeConfig) -> TAMPCConfig:
    """TAMPC on the rope (paper IV.B): the stuck test and trap distances on the rope centre's R^3
    position (link 12's state entries), the goal cost on that link only, no online residual model.

    Scaled from the peg's numbers (docs/tampc.md): a zero-effort step is 10 % of a full step
    (0.1 of the peg's unit controls, here 0.1 x step_limit_m); the local-mode threshold 12.3 on the
    normalised error ||(X - f) / E|| is for a 5-d state, and a free-space error spread over 81
    dimensions is sqrt(81 / 5) times larger, so it becomes 12.3 x sqrt(81 / 5) = 49.5; E for the
    tools (the MLP moves them exactly by u) is their IK tracking error, ~5 mm.
    """
    nx = 3 * env.n_links + 6
    c = 3 * env.centre_link
    q = [0.0] * nx
    q[c : c + 3] = [1.0, 1.0, 1.0]
    return TAMPCConfig(
        use_gp=False, distance_idx=(c, c + 1, c + 2), goal_q=tuple(q),
        min_effort=0.1 * env.step_limit_m, error_threshold=12.3 * (nx / 5) ** 0.5,
        default_error_scale=5e-3,
    )


def rope_defaults(task: str, method: str) -> TaskDefaults:
    """Table II, rope column: MPPI lambda 0.1, K 300, T 25, Sigma 0.001 I_6 (a covariance), nu 0.5,
    gamma 1.5, delta 1, D_max 3000, zeta 0.75, alpha 0.0008, beta 0.4, eta 0.1, C 10, T_e 5,
    r_g 0.05, r_c 0.01; the voxel prior from the camera's point cloud P (paper III.A.3) and
    visual labels; the partial-SDF baseline with K 3000, T 150 (paper IV.B)."""
    if method not in ROPE_METHODS:
        raise ConfigError(
            f"method {method!r} has no rope implementation yet; the rope runs {list(ROPE_METHODS)}"
        )
    env = RopeConfig()
    lim = env.step_limit_m
    # the partial-SDF baseline plans with K 3000, T 150 (paper IV.B); the others with Table II's
    samples, horizon = (3000, 150) if method == "partial-sdf" else (300, 25)
    # its 313 GFLOP of MLP rollouts per plan in bfloat16 (AMX): 2.5x faster rollouts on one
    # thread, links 1 mm from the float32 ones after 25 steps (benchmarks/bench_partial_sdf.py)
    autocast = "bfloat16" if method == "partial-sdf" else "none"
    return TaskDefaults(
        gpis=rope_gpis_config(),
        mppi=MPPIConfig(
            samples=samples, horizon=horizon, lambda_=0.1, noise_sigma=(0.001,) * 6,
            u_min=(-lim,) * 6, u_max=(lim,) * 6, rollout_autocast=autocast,
        ),
        # J_e's variance "local": an upper bound of the exact one (docs/gpis.md)
        cost=CostConfig(
            alpha=0.0008, beta=0.4, eta=0.1, c=10.0, r_g=0.05, t_e=5, exploration_var="local",
            obstacle_kernel="compiled",
        ),
        tampc=rope_tampc_config(env),
        max_steps=env.max_steps,
        env={k: v for k, v in to_dict(env).items() if k != "max_steps"},
        # the paper tracks the rope (CDCPD2-style, tracking/cdcpd.py); --set estimator=true gives
        # the simulator's state instead
        estimator="cdcpd",
    )


# ----------------------------------------------------------------------------- the point task


def point_defaults(task: str, method: str) -> TaskDefaults:
    """The point task uses the peg's Table II column (horizon 10); TAMPC sees a 3-d state."""
    _needs_no_camera(task, method)
    return TaskDefaults(
        gpis=peg_gpis_config("peg-t"),
        mppi=MPPIConfig(samples=500, horizon=10, lambda_=0.01, noise_sigma=(0.2, 0.2)),
        cost=CostConfig(alpha=0.003, beta=0.6, eta=1.0, c=1000.0, r_g=0.02),
        # Q = diag(1, 1, 0); E = 2e-4 m since its free-space model is exact, so that a push
        # blocked by ~8 % of a full 0.03 m step registers
        tampc=TAMPCConfig(goal_q=(1.0, 1.0, 0.0), default_error_scale=2e-4),
        max_steps=200,
    )


# ----------------------------------------------------------------------------- the table

#: methods that plan on the camera's point cloud (the peg tasks have none: paper IV.A)
NEEDS_CAMERA = ("partial-sdf",)


def _needs_no_camera(task: str, method: str) -> None:
    if method in NEEDS_CAMERA:
        raise ConfigError(f"method {method!r} needs a camera's point cloud; task {task!r} has no camera")


#: task id -> ``defaults(task, method) -> TaskDefaults``
SETTINGS: dict[str, Callable[[str, str], TaskDefaults]] = {
    "peg-u": peg_defaults,
    "peg-i": peg_defaults,
    "peg-t": peg_defaults,
    "peg-random": peg_random_defaults,
    "rope": rope_defaults,
    "point": point_defaults,
}


def task_defaults(task: str, method: str) -> TaskDefaults:
    """The settings of ``method`` on ``task`` (before the method's own switches)."""
    if task not in SETTINGS:
        raise ConfigError(
            f"task {task!r} has no settings; add it to online_gpis.settings.SETTINGS "
            f"(known: {sorted(SETTINGS)})"
        )
    return SETTINGS[task](task, method)


__all__ = ["NEEDS_CAMERA", "ROPE_METHODS", "SETTINGS", "TaskDefaults", "peg_gpis_config", "rope_gpis_config",
           "rope_tampc_config", "task_defaults"]
