"""A run on a layout file (``online-gpis run --layout FILE``) is named after the file: its run
folder, ``summary.json`` (``layout``: stem and path) and figure title; a run without one keeps
its task's name."""

from __future__ import annotations

import json
import types
from pathlib import Path

import pytest

import online_gpis.viz.planar as planar
from online_gpis.cli import main
from online_gpis.tasks.peg.room import episode_title

FAST = ["--quiet", "--max-steps", "2", "--set", "mppi.samples=32"]
# the file's own name (``mine``) differs from its stem: the run is named after the file
LAYOUT = (
    "name: mine\nhole: [0.1, 0.1]\nstart: [0.0, 0.0]\nboxes:\n"
    "  - {centre: [0.05, 0.1, 0.025], size: [0.01, 0.1, 0.02], yaw: 0.3}\n"
)


@pytest.fixture
def titles(monkeypatch):
    """The titles of the planar figures drawn (the figures are still drawn)."""
    seen: list[str] = []
    real = planar.plot_planar_episode

    def spy(*args, **kwargs):
        seen.append(kwargs["title"])
        return real(*args, **kwargs)

    monkeypatch.setattr(planar, "plot_planar_episode", spy)
    return seen


def _one_run(out: Path) -> Path:
    runs = list(out.iterdir())
    assert len(runs) == 1, runs
    return runs[0]


@pytest.mark.sim
def test_layout_run_is_named_after_the_file(tmp_path, capsys, titles):
    layout = tmp_path / "my_room.yaml"
    layout.write_text(LAYOUT)
    out = tmp_path / "runs"
    argv = ["run", "--task", "peg-t", "--layout", str(layout), "--seed", "3", "--out", str(out), *FAST]
    assert main(argv) == 0
    run = _one_run(out)
    assert run.name.endswith("-my_room-gpis-s3") and "peg-t" not in run.name
    summary = json.loads((run / "summary.json").read_text())
    assert summary["layout"] == {"name": "my_room", "path": str(layout)}
    assert summary["task"] == "peg-t"  # the task whose defaults the run used
    assert (run / summary["figure"]).is_file()
    assert titles == [f"my_room (peg-t) / gpis / seed 3: failure in {summary['steps']} steps"]
    printed = capsys.readouterr().out
    assert "FAILURE: my_room / gpis / seed 3" in printed and f"run folder: {run}" in printed

    # redrawn from the folder alone, the figure keeps the name
    from online_gpis.experiments.figures import replot_trial

    replot_trial(run, tmp_path / "again.png")
    assert titles[-1] == titles[0]


def test_run_without_layout_keeps_the_task_name(tmp_path, titles):
    out = tmp_path / "runs"
    assert main(["run", "--task", "point", "--out", str(out), *FAST]) == 0
    run = _one_run(out)
    assert run.name.endswith("-point-gpis-s0")
    summary = json.loads((run / "summary.json").read_text())
    assert "layout" not in summary and summary["task"] == "point"
    assert titles and titles[0].startswith("point / gpis / seed 0: ")


def test_peg_title_without_layout_is_the_records():
    cfg = types.SimpleNamespace(task="peg-u", method="tampc", seed=1, layout=None)
    record = types.SimpleNamespace(cfg=cfg, title="peg-u / tampc / seed 1: success in 9 steps")
    assert episode_title(record) == record.title
    record.cfg = types.SimpleNamespace(**{**vars(cfg), "layout": "rooms/cup.json"})
    assert episode_title(record) == "cup (peg-u) / tampc / seed 1: success in 9 steps"
