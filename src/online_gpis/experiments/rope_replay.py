"""Replay a rope run's recorded actions open loop, to read what its ``steps.csv`` does not hold.

A rope episode is deterministic given its config and seed: the controller's actions (``u0`` ..
``u5``, written with ``repr``) fed back to a fresh :class:`~online_gpis.tasks.rope.env.RopeEnv`
give the same physics, step for step, on the machine and code that made the run (the camera's
noise and lost frames draw from their own generator and do not touch the physics). The replay
checks that: every step's state must match the recorded ``x*`` to ``tol``, or it stops with a
:class:`ReplayDiverged` naming the step (another CPU model rounds differently; other code is other
physics).

What it adds: the contacts with the hook of each step, the robot's included, and at each of the
step's physics substeps. Runs recorded before ``info["robot_hook_contact"]`` existed hold only
the rope's (``in_contact``); an arm pressed against the hook shows there only as its tool lagging
its command (``info_track_error_m``). Runs recorded before ``info["rope_hook_substeps"]`` read
contact at the step's end only: a brush with the hook that begins and ends inside one step (50
physics substeps of 2 ms) is not in them.

A *void* run (``status.json`` status error, for example an unstable simulation) has no
``steps.csv``; its per-step records are in ``steps.live.jsonl`` up to the step that raised, and
the replay reads those (the raising step's action was never recorded).

>>> r = replay_hook_contacts("results/robust_rope_mass2_b/rope/gpis/seed-007")
>>> int(r.robot_hook.sum()), r.touching[300]
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from online_gpis.config import ConfigError
from online_gpis.experiments.records import void_reason


class ReplayDiverged(RuntimeError):
    """The replayed states left the recorded ones (another machine or other physics code)."""


@dataclass
class HookContacts:
    """Per-step contact truth of a replayed rope episode; T steps, in the order of ``steps.csv``.

    Attributes:
        t: (T,) the recorded step numbers.
        rope_hook: (T,) bool, any rope link on the hook (equals the recorded ``in_contact``).
        robot_hook: (T,) bool, any robot geom on the hook.
        touching: T lists of (what touches the hook, hook geom) names
            (:meth:`RopeEnv.hook_contacts`).
        tool_lag: (T,) m, the farther tool's distance from its command (``info["track_error_m"]``).
        rope_substeps: (T,) int, how many of the step's physics substeps ended with the rope on
            the hook (``info["rope_hook_substeps"]``; ``rope_hook`` reads the step's end only).
        robot_substeps: (T,) int, the same for the robot (``info["robot_hook_substeps"]``).
        max_deviation: the largest |replayed - recorded| state component over the episode (m).
        void: for a void run, the error that ended it (``status.json``'s reason); None otherwise.
    """

    t: np.ndarray
    rope_hook: np.ndarray
    robot_hook: np.ndarray
    touching: list[list[tuple[str, str]]]
    tool_lag: np.ndarray
    rope_substeps: np.ndarray
    robot_substeps: np.ndarray
    max_deviation: float
    void: str | None = None


def read_run(run_dir: str | Path) -> tuple[dict, list[dict], str | None]:
    """(config.json, the per-step rows, the void reason or None) of a rope run folder.

    The rows are ``steps.csv``'s (strings), or for a void run ``steps.live.jsonl``'s (numbers).
    Raises ConfigError for a folder that is not a rope run's.
    """
    run_dir = Path(run_dir)
    conf, steps, live = run_dir / "config.json", run_dir / "steps.csv", run_dir / "steps.live.jsonl"
    if not conf.is_file():
        raise ConfigError(f"{run_dir}: no config.json (not a run folder)")
    void = None if steps.is_file() else void_reason(run_dir)
    if not steps.is_file() and (void is None or not live.is_file()):
        raise ConfigError(f"{run_dir}: no steps.csv (not a finished run folder, nor a void one "
                          "with status.json and steps.live.jsonl)")
    try:
        config = json.loads(conf.read_text())
    except ValueError as e:
        raise ConfigError(f"{run_dir}: config.json is damaged: {e}") from None
    if not isinstance(config, dict) or not isinstance(config.get("config"), dict):
        raise ConfigError(f"{run_dir}: config.json holds no run config")
    task = config["config"].get("task")
    if task != "rope":
        raise ConfigError(f"{run_dir}: a {task!r} run; only rope runs replay")
    name = steps.name if void is None else live.name
    if void is None:
        with steps.open() as fh:
            rows: list[dict] = list(csv.DictReader(fh))
    else:
        try:
            rows = [json.loads(line) for line in live.read_text().splitlines() if line.strip()]
        except ValueError as e:
            raise ConfigError(f"{run_dir}: {name} is damaged: {e}") from None
    if not rows or any(f"u{i}" not in rows[0] for i in range(6)):
        raise ConfigError(f"{run_dir}: {name} holds no actions u0..u5")
    return config, rows, void


def replay_hook_contacts(run_dir: str | Path, tol: float = 1e-9,
                         progress: Callable[[int, int], None] | None = None) -> HookContacts:
    """Replay ``run_dir``'s actions and read the hook's contacts after every step.

    Args:
        run_dir: a rope run folder (``config.json``, ``steps.csv``), or a void one
            (``status.json`` status error, ``steps.live.jsonl``).
        tol: the largest state deviation (m) accepted before :class:`ReplayDiverged`.
        progress: called as ``progress(step_index, T)`` after each step.

    Raises:
        ConfigError: not a rope run folder, or its config does not load here.
        ReplayDiverged: a replayed state is more than ``tol`` from the recorded one.
    """
    from online_gpis.config import from_dict
    from online_gpis.experiments.run import RunConfig
    from online_gpis.tasks.rope.env import RopeEnv
    from online_gpis.tasks.rope.room import rope_config

    run_dir = Path(run_dir)
    config, rows, void = read_run(run_dir)
    try:
        cfg = from_dict(RunConfig, config["config"])
        env = RopeEnv(rope_config(cfg))
    except (ValueError, TypeError, KeyError) as e:
        raise ConfigError(f"{run_dir}: its config does not build here: {e}") from e
    T = len(rows)
    rope_hook = np.zeros(T, dtype=bool)
    robot_hook = np.zeros(T, dtype=bool)
    lag = np.zeros(T)
    substeps = np.zeros((T, 2), dtype=np.int64)
    touching: list[list[tuple[str, str]]] = []
    worst = 0.0
    try:
        env.reset(seed=cfg.seed)
        for k, r in enumerate(rows):
            u = np.array([float(r[f"u{i}"]) for i in range(6)])
            obs, _, _, _, info = env.step(u)
            recorded = np.array([float(r[f"x{i}"]) for i in range(env.nx)])
            dev = float(np.abs(obs - recorded).max())
            worst = max(worst, dev)
            if not dev <= tol:
                raise ReplayDiverged(
                    f"{run_dir}: the replay left the recorded states at step {r['t']} by {dev:.3g} m "
                    f"(tolerance {tol:g}); replay on the machine and code that made the run "
                    f"(config.json: commit {config.get('git_sha')}, started {config.get('started')})"
                )
            rope_hook[k] = info["in_contact"]
            robot_hook[k] = env.robot_hook_contact()
            lag[k] = info["track_error_m"]
            substeps[k] = info["rope_hook_substeps"], info["robot_hook_substeps"]
            touching.append(env.hook_contacts())
            if progress is not None:
                progress(k, T)
    finally:
        env.close()
    t = np.array([int(r["t"]) for r in rows])
    return HookContacts(t, rope_hook, robot_hook, touching, lag, substeps[:, 0], substeps[:, 1], worst,
                        void)
