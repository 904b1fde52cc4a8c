"""The published numbers the run configs must carry, each pinned once, here and nowhere else.

* The paper's Table II, one column per task (as docs/peg_task.md, "The paper's Table II, peg
  column", and docs/rope_task.md, "Where the numbers come from", transcribe it).
* The rope baselines' numbers of the paper's section IV.B (partial-view SDF: K 3000, T 150;
  TAMPC: the stuck test on the rope centre's position, no online residual model).
* The TAMPC facts of docs/tampc.md ("The TAMPC facts used"; the numbers marked *ours* there
  are not pinned).

A value changed on purpose is changed in the table and in the docs that transcribe it.
"""

from __future__ import annotations

from functools import cache

import pytest

from online_gpis.experiments.run import make_config

_PEG = {
    "mppi.lambda_": 0.01, "mppi.samples": 500, "mppi.noise_sigma": (0.2, 0.2),
    "gpis.nu": 1.5, "gpis.gamma": 1.0, "gpis.d_max": 3000,
    "cost.alpha": 0.003, "cost.beta": 0.6, "cost.eta": 1.0, "cost.c": 1000.0, "cost.r_g": 0.02,
}

#: Table II, per task: dotted config path -> the paper's value
TABLE_II = {
    "peg-u": {**_PEG, "mppi.horizon": 15, "gpis.delta": 0.25, "gpis.zeta": 0.9},
    "peg-i": {**_PEG, "mppi.horizon": 20, "gpis.delta": 1.0, "gpis.zeta": 0.85},
    "peg-t": {**_PEG, "mppi.horizon": 10, "gpis.delta": 1.0, "gpis.zeta": 0.85},
    "rope": {
        "mppi.lambda_": 0.1, "mppi.samples": 300, "mppi.horizon": 25, "mppi.noise_sigma": (0.001,) * 6,
        "gpis.nu": 0.5, "gpis.gamma": 1.5, "gpis.delta": 1.0, "gpis.d_max": 3000, "gpis.zeta": 0.75,
        "gpis.r_c": 0.01, "cost.alpha": 0.0008, "cost.beta": 0.4, "cost.eta": 0.1, "cost.c": 10.0,
        "cost.t_e": 5, "cost.r_g": 0.05,
    },
}

#: the rope baselines, paper IV.B: (task, method) -> path -> value
ROPE_BASELINES = {
    ("rope", "partial-sdf"): {"mppi.samples": 3000, "mppi.horizon": 150},
    ("rope", "tampc"): {"tampc.distance_idx": (36, 37, 38), "tampc.use_gp": False},
}

_TAMPC = {
    "error_threshold": 12.3, "gp_window": 50, "gp_steps": 15, "gp_lr": 0.1, "rollout_samples": 10,
    "leave_local_steps": 3, "speed_window": 5, "stuck_factor": 0.6, "distance_idx": (0, 1),
    "recovery_horizon": 5, "recovery_exit_steps": 3, "recovery_max_steps": 20,
    "trap_cost_cap": 1e5, "trap_weight_init": 1.0, "trap_weight_decay": 0.9,
    "trap_renorm": "original", "n_nominal_targets": 5, "n_free_targets": 4,
    "bandit_arms": 100, "thompson_every": 3, "bandit_obs_noise": 0.3, "bandit_process_noise": 0.1,
    "goal_q": (1.0, 1.0, 0.0, 0.0, 0.0), "control_r": 0.01, "terminal_weight": 50.0,
}

#: docs/tampc.md on the peg tasks: field -> value (speed window 15 on Peg-U, decay 0.95 on Peg-I)
TAMPC_FACTS = {
    "peg-u": {**_TAMPC, "speed_window": 15},
    "peg-i": {**_TAMPC, "trap_weight_decay": 0.95},
    "peg-t": _TAMPC,
}


@cache
def _config(task: str, method: str):
    return make_config(task, method)  # frozen: one per (task, method)


def _get(cfg: object, path: str) -> object:
    for name in path.split("."):
        cfg = getattr(cfg, name)
    return cfg


def _rows():
    for task, column in TABLE_II.items():
        for path, value in column.items():
            yield pytest.param((task, "gpis"), path, value, id=f"table2-{task}-{path}")
    for (task, method), column in ROPE_BASELINES.items():
        for path, value in column.items():
            yield pytest.param((task, method), path, value, id=f"iv.b-{task}-{method}-{path}")
    for task, column in TAMPC_FACTS.items():
        for name, value in column.items():
            yield pytest.param((task, "tampc"), f"tampc.{name}", value, id=f"tampc-{task}-{name}")


@pytest.mark.parametrize(("run", "path", "value"), list(_rows()))
def test_run_config_carries_the_published_number(run, path, value):
    task, method = run
    assert _get(_config(task, method), path) == value
