"""What a run watches without touching: surface recovery every k steps and at the end, and the
episode recording (``record=rerun``). Everything here only reads the env, the estimator and the
controller, so the trajectory is the same with it on or off (``tests/experiments/test_watch.py``).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from online_gpis.experiments.recording import RecordingSettings, RerunRecorder
from online_gpis.experiments.surface import measure, step_columns
from online_gpis.tasks.base import TaskBinding


def check_recording(record: str) -> None:
    """``record`` is "none" or "rerun" with the viz extra installed; else ConfigError with the
    install line (before a run starts)."""
    import importlib.util

    from online_gpis.config import ConfigError

    if record == "rerun" and any(importlib.util.find_spec(m) is None for m in ("rerun", "skimage")):
        raise ConfigError("record=rerun needs the viz extra: pip install 'online-gpis[viz]' "
                          "(rerun-sdk, scikit-image)")


class WatchSettings(RecordingSettings, Protocol):
    """The run settings the watchers read (fields of ``RunConfig``)."""

    @property
    def figure(self) -> bool: ...


class EpisodeWatch:
    """Per-step and end-of-episode observers of one run.

    Args:
        cfg: the run config (``surface``, ``record``, ``recording``).
        binding: the bound task; ctrl: the controller (read only).
        out: the run folder, or ``None`` (no recording without a folder).
    """

    def __init__(self, cfg: WatchSettings, binding: TaskBinding, ctrl: Any, out: Path | None) -> None:
        self.cfg, self.binding, self.ctrl, self.out = cfg, binding, ctrl, out
        self.recorder = None
        self.record_s: list[float] = []
        if cfg.record == "rerun" and out is not None:
            self.recorder = RerunRecorder(cfg, binding, ctrl, out / "episode.rrd")

    def start(self, state: np.ndarray, estimate: np.ndarray, frame: Any) -> None:
        """Step 0: the scene, the true obstacles and the first plan."""
        if self.recorder is not None:
            t0 = time.perf_counter()
            self.recorder.log_step(0, state, estimate, frame, {})
            self.record_s.append(time.perf_counter() - t0)

    def step(
        self, t: int, states: list[np.ndarray], contacts: list[int], estimate: np.ndarray, frame: Any,
        row: dict[str, Any],
    ) -> dict[str, Any]:
        """After control step ``t`` (``states``: the true states so far, the newest last;
        ``contacts``: per step so far): the surface columns every ``surface.every_k`` steps and
        the recording; returns the columns to add to the step's row (``record_s``: timing)."""
        extra: dict[str, Any] = {}
        k = self.cfg.surface.every_k
        surface = None
        if k and t % k == 0:
            surface = measure(self.cfg, getattr(self.ctrl, "gpis", None), self.binding,
                              np.stack(states), np.asarray(contacts, dtype=bool))
            extra.update(step_columns(surface))
        if self.recorder is not None:
            t0 = time.perf_counter()
            self.recorder.log_step(t, states[-1], estimate, frame, {**row, **extra})
            extra["record_s"] = time.perf_counter() - t0
            self.record_s.append(extra["record_s"])
        return extra

    def finish(self, states: np.ndarray, contacts: list[int], has_gpis: bool) -> dict[str, Any]:
        """The summary's additions: ``surface`` (the end-of-episode metric) and, with a recording,
        its file and the mean time it added per step."""
        add: dict[str, Any] = {}
        gpis = getattr(self.ctrl, "gpis", None) if has_gpis else None
        surface = measure(self.cfg, gpis, self.binding, states, np.asarray(contacts, dtype=bool))
        if surface is not None:
            add["surface"] = surface
            if self.cfg.figure and self.out is not None:  # beside Fig. 2 / Fig. 4
                from online_gpis.experiments.surface import plot_surface, task_truth

                truth = task_truth(self.cfg.task, self.binding, states, np.asarray(contacts, dtype=bool))
                title = f"{self.cfg.task} / {self.cfg.method} / seed {self.cfg.seed}: surface recovery"
                plot_surface(self.out / "surface.png", gpis, truth, surface, self.cfg.cost.use_uncertainty,
                             title)
                add["surface_figure"] = "surface.png"
        if self.recorder is not None:
            t0 = time.perf_counter()
            path = self.recorder.finish(surface)
            self.record_s.append(time.perf_counter() - t0)
            add["recording"] = {"file": path.name, "record_s_mean": float(np.mean(self.record_s)),
                                "record_s_total": float(np.sum(self.record_s))}
        return add
