"""The room of ``peg-random``: the peg room on the generated board of each run's seed.

A run of ``peg-random`` with seed ``s`` plays on board ``peg-random-<s>``
(:mod:`online_gpis.tasks.peg.random_layout`), so a sweep's N seeds are N boards; ``--set
env.layout_seed=K`` fixes board K for every seed, and ``--layout FILE`` replaces the generated
board by a file (e.g. one written by ``scripts/make_random_layouts.py``). Everything else is the peg
room's (:mod:`online_gpis.tasks.peg.room`): the free-space MLP, the Fig. 2 plot; its settings are
Peg-I's column of Table II (horizon 20: the generated bars are as long as Peg-I's;
:mod:`online_gpis.settings`).

A run folder keeps its board as ``<board name>.yaml`` (``peg-random-7.yaml``: written with the
figure, listed with its checksum in ``summary.json``'s ``files``; ``--layout`` reruns it, and the
run is named after it); ``config.json`` records the task, the seed and ``env.layout_seed`` it was
generated from.
"""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

from online_gpis.config import ConfigError
from online_gpis.tasks.base import EpisodeRecord, TaskBinding, TaskSettings
from online_gpis.tasks.peg import room as peg_room

TASK_ID = "peg-random"


def layout_seed(cfg: TaskSettings) -> int:
    """The generator seed of the run's board: ``env.layout_seed``, or the run's seed."""
    seed = dict(cfg.env).get("layout_seed")
    return cfg.seed if seed is None else seed


def validate(cfg: TaskSettings) -> None:
    """``env.layout_seed`` is empty or a non-negative integer; the other env options are the
    peg room's (``PegConfig`` fields)."""
    seed = layout_seed(cfg)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"env.layout_seed must be a non-negative integer (or null), got {seed!r}")
    rest = {k: v for k, v in dict(cfg.env).items() if k != "layout_seed"}
    peg_room.check_env_options(rest, cfg.max_steps)


def board(cfg: TaskSettings) -> str:
    """The layout the run plays on: its ``--layout`` file, else ``peg-random-<layout seed>``."""
    from online_gpis.tasks.peg.random_layout import layout_name

    return cfg.layout if cfg.layout is not None else layout_name(layout_seed(cfg))


def bind(cfg: TaskSettings) -> TaskBinding:
    """The peg room's binding on the run's board (:func:`board`)."""
    validate(cfg)
    env = {k: v for k, v in dict(cfg.env).items() if k != "layout_seed"}  # the rest: PegConfig's
    return peg_room.bind(replace(cfg, layout=board(cfg), env=env))


def plot_episode(path: Path, record: EpisodeRecord) -> list[Path]:
    """The peg room's Fig. 2, and the board kept in the run folder (:func:`save_board`)."""
    paths = peg_room.plot_episode(path, record)
    save_board(Path(path).parent, record)
    return paths


def board_file(name: str) -> str:
    """The file name of a board in a run folder: ``<name>.yaml`` (odd characters as ``_``)."""
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")
    return f"{stem or 'layout'}.yaml"


def save_board(folder: Path, record: EpisodeRecord) -> Path | None:
    """Write the run's board to ``folder/<board name>.yaml`` (a layout file: ``--layout`` reruns
    it) when ``folder`` is a run folder (has config.json) that has none yet; returns the path
    written. A redrawn figure elsewhere (``online-gpis figures --trial``) writes nothing."""
    from online_gpis.tasks.peg.random_layout import generate, layout_comment

    layout, cfg = record.binding.env.layout, record.cfg
    target = folder / board_file(layout.name)
    if not (folder / "config.json").is_file() or target.exists():
        return None
    if cfg.layout is None:
        comment = layout_comment(generate(layout_seed(cfg)))
    else:
        comment = f"{layout.name}: the board of this {TASK_ID} run, from the file {cfg.layout}"
    return layout.save(target, comment)


#: H for the surface-recovery metric (experiments/surface.py)
from online_gpis.tasks.truth import peg_true_obstacles as true_obstacles  # noqa: E402, F401
