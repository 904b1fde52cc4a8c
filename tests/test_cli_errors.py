"""Bad input through the CLI: one line on stderr, exit status 2, nothing (new) left on disk.

Runs use the simulator-free point task with 32 samples and 3 steps (about a second each); the
layout cases build the peg env only as far as its layout check.
"""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from online_gpis.cli import main

FAST = ["--set", "mppi.samples=32", "--set", "figure=false"]
RUN = ["run", "--task", "point", "--quiet", "--max-steps", "3", *FAST]
SWEEP = ["sweep", "--tasks", "point", "--methods", "gpis", "--quiet", "--set", "max_steps=3", *FAST]


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*")) if root.exists() else []


def _fails(capsys: pytest.CaptureFixture[str], argv: list[str], match: str) -> str:
    """``main(argv)`` returns 2 with one line on stderr that contains ``match``."""
    capsys.readouterr()
    assert main(argv) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith(f"online-gpis {argv[0]}: error: "), err
    assert match in err[0], err[0]
    return err[0]


def _cli(*argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", "online_gpis.cli", *argv], cwd=cwd, env=env,
        capture_output=True, text=True, timeout=120,
    )


def _last_error(proc: subprocess.CompletedProcess[str]) -> str:
    """The process's stderr has no traceback; its last line (PyBullet prints a banner first)."""
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc.stderr.strip().splitlines()[-1]


# ----------------------------------------------------------------------------- run: layouts

_T = {"name": "t", "hole": [-0.04, 0.125], "start": [0.15, 0.07],
      "boxes": [{"name": "stem", "centre": [0.0, 0.075, 0.025], "size": [0.03, 0.18, 0.018]}]}


def _layout(**change: object) -> dict:
    d = json.loads(json.dumps(_T))
    for k, v in change.items():
        if v is None:
            d.pop(k)
        elif k == "size":
            d["boxes"][0]["size"] = v
        else:
            d[k] = v
    return d


@pytest.mark.parametrize(
    ("layout", "match"),
    [
        (_layout(start=[0.0, 0.075]), "inside wall 'stem'"),
        (_layout(hole=[9.0, 0.0]), "hole"),
        (_layout(size=[0.03, -0.18, 0.018]), "size must be positive"),
        (_layout(start=[float("nan"), 0.0]), "start"),
        (_layout(hole=None), "missing required key(s) ['hole']"),
    ],
    ids=["start-in-wall", "hole-off-board", "negative-size", "nan", "missing-key"],
)
def test_bad_layout_writes_nothing(tmp_path, capsys, layout, match):
    path = tmp_path / "layout.json"
    path.write_text(json.dumps(layout))  # NaN as JSON's NaN
    out = tmp_path / "runs"
    _fails(capsys, ["run", "--task", "peg-t", "--quiet", "--layout", str(path), "--out", str(out)], match)
    assert not out.exists()


def test_layout_on_a_task_without_layouts_is_refused(tmp_path, capsys):
    out = tmp_path / "runs"
    _fails(capsys, [*RUN, "--layout", "x.yaml", "--out", str(out)], "takes no layout files")
    assert not out.exists()


# ----------------------------------------------------------------------------- run: options

def test_max_steps_zero_is_refused(tmp_path, capsys):
    out = tmp_path / "runs"
    _fails(capsys, [*RUN, "--max-steps", "0", "--out", str(out)], "max_steps must be >= 1, got 0")
    assert not out.exists()


def test_bad_device_names_write_nothing(tmp_path, capsys):
    out = tmp_path / "runs"
    _fails(capsys, [*RUN, "--set", "device=foo", "--out", str(out)], "'foo' is not a device name")
    _fails(capsys, ["config", "--task", "point", "--set", "device=meta"], "not a device name")
    assert not out.exists()


@pytest.mark.skipif(torch.cuda.device_count() > 7, reason="this machine has a cuda:7")
def test_missing_cuda_device_writes_nothing(tmp_path, capsys):
    out = tmp_path / "runs"
    _fails(capsys, [*RUN, "--set", "device=cuda:7", "--out", str(out)], "device: 'cuda:7', but")
    assert not out.exists()


def test_device_error_has_no_traceback(tmp_path):
    proc = _cli(*RUN, "--set", "device=foo", "--out", "runs", cwd=tmp_path)
    assert proc.returncode == 2
    assert _last_error(proc).startswith("online-gpis run: error: device: 'foo'")
    assert _files(tmp_path) == []


def test_out_under_a_plain_file_names_the_path(tmp_path, capsys):
    (tmp_path / "plain").write_text("")
    line = _fails(capsys, [*RUN, "--out", str(tmp_path / "plain" / "x")], "cannot create run folder")
    assert str(tmp_path / "plain" / "x") in line and "Not a directory" in line
    assert _files(tmp_path) == ["plain"]


def test_out_in_a_read_only_place_names_the_path(tmp_path, capsys):
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        parent = ro
    elif Path("/sys").is_dir():  # root may write anywhere but /sys
        parent = Path("/sys")
    else:
        pytest.skip("no read-only place for root")
    target = parent / "online-gpis-test" / "runs"
    try:
        line = _fails(capsys, [*RUN, "--out", str(target)], "cannot create run folder")
        assert str(target) in line
        assert not (parent / "online-gpis-test").exists()
    finally:
        if parent != Path("/sys"):
            parent.chmod(0o755)


def test_a_good_run_still_writes_its_folder(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main([*RUN, "--out", str(out)]) == 0
    (folder,) = out.iterdir()
    names = {p.name for p in folder.iterdir()}
    assert {"config.json", "steps.csv", "summary.json"} <= names
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["steps"] == 3 and set(summary["files"]) >= {"config.json", "steps.csv"}


# ----------------------------------------------------------------------------- sweep

@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--tasks", "point,peg-x"], "peg-x/gpis: unknown task 'peg-x'"),
        (["--set", "gpis.zeta=2"], "point/gpis: gpis.zeta must be in (0, 1)"),
        (["--set", "mppi.bogus=1"], "mppi.bogus"),
        (["--set", "device=foo"], "'foo' is not a device name"),
        (["--set", "layout=x.yaml"], "takes no layout files"),
        (["--trials", "0"], "--trials must be >= 1"),
    ],
    ids=["unknown-task", "bad-value", "unknown-key", "bad-device", "layout-on-point", "no-trials"],
)
def test_sweep_validates_the_whole_grid_first(tmp_path, capsys, extra, match):
    out = tmp_path / "res"
    _fails(capsys, [*SWEEP, "--trials", "1", *extra, "--out", str(out)], match)
    assert not out.exists()


def test_sweep_grid_checks_layout_files(tmp_path, capsys):
    path = tmp_path / "layout.json"
    path.write_text(json.dumps(_layout(start=[0.0, 0.075])))
    out = tmp_path / "res"
    argv = ["sweep", "--tasks", "peg-t", "--methods", "gpis,tampc", "--trials", "2", "--quiet",
            "--set", f"layout={path}", "--out", str(out)]
    _fails(capsys, argv, "peg-t/gpis: ")
    assert not out.exists()


def test_sweep_on_a_folder_in_use_is_refused(tmp_path, capsys):
    out = tmp_path / "res"
    out.mkdir()
    with (out / ".sweep.lock").open("w") as f:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running sweep holds it
        _fails(capsys, [*SWEEP, "--trials", "1", "--out", str(out)], f"another sweep is running in {out}")
        proc = _cli(*SWEEP, "--trials", "1", "--out", str(out), cwd=tmp_path)
        assert proc.returncode == 2 and "another sweep is running" in _last_error(proc)
    assert _files(out) == [".sweep.lock"]


def test_sweep_out_under_a_plain_file(tmp_path, capsys):
    (tmp_path / "plain").write_text("")
    _fails(capsys, [*SWEEP, "--trials", "1", "--out", str(tmp_path / "plain" / "res")],
           "cannot create sweep folder")


def _error_trial(trial: Path) -> None:
    """Make a finished trial look like one that raised (as a crashed episode leaves it)."""
    from online_gpis.experiments.records import write_summary

    s = json.loads((trial / "summary.json").read_text())
    s.update(status="error", error="RuntimeError: boom", success=None, steps=None)
    write_summary(trial / "summary.json", s)  # sealed, as the sweep writes it


def test_resume_retries_error_trials_with_retry_errors(tmp_path, capsys):
    out = tmp_path / "res"
    assert main([*SWEEP, "--trials", "2", "--out", str(out)]) == 0
    trial = out / "point" / "gpis" / "seed-001"
    _error_trial(trial)
    capsys.readouterr()
    assert main([*SWEEP, "--trials", "2", "--out", str(out)]) == 0  # kept, and said how to retry
    assert "1 errors; --retry-errors runs them again" in capsys.readouterr().out
    assert json.loads((trial / "summary.json").read_text())["status"] == "error"
    assert main([*SWEEP, "--trials", "2", "--out", str(out), "--retry-errors"]) == 0
    assert "(0 errors)" in capsys.readouterr().out
    s = json.loads((trial / "summary.json").read_text())
    assert s["status"] == "ok" and s["steps"] == 3
    assert not list(out.glob("*/*/.tmp-*"))


# ----------------------------------------------------------------------------- damaged trials

def test_damaged_trials_are_named_and_redone(tmp_path, capsys):
    out = tmp_path / "res"
    assert main([*SWEEP, "--trials", "2", "--out", str(out)]) == 0
    good = json.loads((out / "point/gpis/seed-001/summary.json").read_text())
    steps = out / "point/gpis/seed-000/steps.csv"
    steps.write_bytes(steps.read_bytes()[:60])  # truncated
    summary = out / "point/gpis/seed-001/summary.json"
    summary.write_bytes(summary.read_bytes()[:40])  # truncated
    before = {p: p.stat().st_mtime_ns for p in out.iterdir() if p.is_file()}

    line = _fails(capsys, ["table", str(out)], "2 damaged trial(s)")
    assert f"{out}/point/gpis/seed-000: steps.csv has 60 bytes" in line
    assert f"{out}/point/gpis/seed-001: summary.json is not valid JSON" in line
    _fails(capsys, ["figures", str(out)], "2 damaged trial(s)")
    assert {p: p.stat().st_mtime_ns for p in out.iterdir() if p.is_file()} == before
    assert not (out / "comparison.png").exists()

    assert main([*SWEEP, "--trials", "2", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"sweep: redoing damaged trial {out}/point/gpis/seed-000: steps.csv" in err
    assert f"sweep: redoing damaged trial {out}/point/gpis/seed-001: summary.json" in err
    again = json.loads(summary.read_text())
    assert again["status"] == "ok" and set(again["files"]) == set(good["files"])
    assert main(["table", str(out)]) == 0
    # the sweep's --set overrides label the row (figure=false only changes the recording)
    assert "| point | gpis [max_steps=3, mppi.samples=32] | 2 | 0 |" in capsys.readouterr().out
    assert not list(out.glob("*/*/.tmp-*"))


# ----------------------------------------------------------------------------- table / figures

def test_table_and_figures_on_a_folder_without_trials(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    _fails(capsys, ["table", str(empty)], f"no finished trials under {empty}")
    _fails(capsys, ["figures", str(empty)], f"no finished trials under {empty}")
    assert _files(empty) == []
    _fails(capsys, ["table", str(tmp_path / "nope")], "no such results folder or trials.csv")


# ----------------------------------------------------------------------------- issue 22
# results that cannot be faked, mixed or lost: one line naming the problem, a non-zero exit,
# nothing half-written or lost

def _sweep(out: Path, trials: int = 2, *extra: str) -> None:
    assert main([*SWEEP, "--trials", str(trials), "--out", str(out), *extra]) == 0


# 1. the sweep touches only what it wrote

def test_sweep_refuses_a_folder_of_someone_elses_and_removes_nothing(tmp_path, capsys):
    d = tmp_path / "home"
    (d / "photos/2024/.tmp-edits").mkdir(parents=True)
    (d / "photos/2024/.tmp-edits/a.txt").write_text("keep")
    (d / "table1.md").write_text("notes")
    before = {p: p.read_bytes() for p in d.rglob("*") if p.is_file()}
    _fails(capsys, [*SWEEP, "--trials", "1", "--out", str(d)], f"--out {d} is not a sweep folder")
    assert {p: p.read_bytes() for p in d.rglob("*") if p.is_file()} == before
    assert _files(d) == ["photos", "photos/2024", "photos/2024/.tmp-edits",
                         "photos/2024/.tmp-edits/a.txt", "table1.md"]


def test_sweep_keeps_foreign_tables_and_tmp_folders_in_its_own_folder(tmp_path, capsys):
    out = tmp_path / "res"
    _sweep(out, 1)
    theirs = out / "point" / "gpis" / ".tmp-mine"  # a .tmp- folder the sweep did not make
    theirs.mkdir()
    (theirs / "a.txt").write_text("keep")
    _sweep(out, 2)
    assert (theirs / "a.txt").read_text() == "keep"
    (out / "table1.md").write_text("my notes")
    again = [*SWEEP, "--trials", "2", "--out", str(out)]
    _fails(capsys, again, f"{out / 'table1.md'} was not written by online-gpis")
    _fails(capsys, ["table", str(out)], "table1.md was not written by online-gpis")
    assert (out / "table1.md").read_text() == "my notes"
    (out / "table1.md").unlink()
    (out / "sweep.json").write_text(json.dumps({"photos": 3}))
    _fails(capsys, again, "sweep.json was not written by online-gpis sweep")
    assert json.loads((out / "sweep.json").read_text()) == {"photos": 3}


# 2. run folders are unique

def test_two_runs_started_in_the_same_second_get_two_folders(tmp_path, capsys, monkeypatch):
    import time

    from online_gpis.experiments.run import NewRunFolder

    monkeypatch.setattr(time, "strftime", lambda fmt, *a: "20240101-000000")
    out = tmp_path / "runs"
    for zeta in ("0.8", "0.9"):
        assert main([*RUN, "--set", f"gpis.zeta={zeta}", "--out", str(out)]) == 0
    a, b = sorted(out.iterdir())
    assert (a.name, b.name) == ("20240101-000000-point-gpis-s0", "20240101-000000-point-gpis-s0-2")
    zetas = [json.loads((f / "config.json").read_text())["config"]["gpis"]["zeta"] for f in (a, b)]
    assert zetas == [0.8, 0.9]
    assert main(["table", str(out)]) == 0  # both intact, each its own row
    folder = NewRunFolder(out, a.name)
    assert folder.create() == out / f"{a.name}-3" and folder.path == out / f"{a.name}-3"


def test_run_into_a_folder_that_holds_a_run_is_refused(tmp_path):
    from online_gpis.config import ConfigError
    from online_gpis.experiments.run import make_config, run_episode

    cfg = make_config("point", "gpis", 0, ["mppi.samples=32", "max_steps=2", "figure=false"])
    run_episode(cfg, tmp_path / "a", progress=False)
    before = {p.name: p.read_bytes() for p in (tmp_path / "a").iterdir()}
    with pytest.raises(ConfigError, match="already holds a run"):
        run_episode(cfg, tmp_path / "a", progress=False)
    assert {p.name: p.read_bytes() for p in (tmp_path / "a").iterdir()} == before


# 3. summary.json is sealed and checked against config.json and steps.csv

def _reseal(summary: Path, **change: object) -> None:
    """Edit a summary as a careful faker would: the change, then a fresh seal."""
    from online_gpis.experiments.records import write_summary

    s = json.loads(summary.read_text())
    for k, v in change.items():
        if v is None:
            s.pop(k, None)
        else:
            s[k] = v
    write_summary(summary, s)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"plain": {"success": True}}, "summary.json was changed after the trial finished"),
        ({"success": True}, "says success True but the last step of steps.csv says False"),
        ({"steps": -40}, "steps must be a non-negative integer, got -40"),
        ({"steps": 2}, "says 2 steps but steps.csv has 3"),
        ({"task": None}, "summary.json: no task"),
        ({"method": "tampc"}, "says method 'tampc' but config.json says 'gpis'"),
        ({"files": None, "summary_sha256": None}, "lists no files"),
    ],
    ids=["edited", "success", "negative-steps", "steps", "no-task", "method", "no-files"],
)
def test_faked_summaries_are_named_and_not_counted(tmp_path, capsys, change, match):
    out = tmp_path / "res"
    _sweep(out, 1)
    summary = out / "point/gpis/seed-000/summary.json"
    if "plain" in change:  # edited without a new seal
        s = json.loads(summary.read_text())
        s.update(change["plain"])
        summary.write_text(json.dumps(s))
    else:
        _reseal(summary, **change)
    line = _fails(capsys, ["table", str(out)], match)
    assert f"{out}/point/gpis/seed-000: " in line


def test_a_copied_trial_with_its_seed_edited_is_refused(tmp_path, capsys):
    import shutil

    out = tmp_path / "res"
    _sweep(out, 1)
    copy = out / "point/gpis/seed-005"
    shutil.copytree(out / "point/gpis/seed-000", copy)
    _reseal(copy / "summary.json", seed=5)
    line = _fails(capsys, ["table", str(out)], "says seed 5 but config.json says 0 (copied or edited?)")
    assert str(copy) in line
    _reseal(copy / "summary.json", seed=0)  # and as seed 0, it lies in another trial's folder
    _fails(capsys, ["table", str(out)], "is trial 'point/gpis/seed-000' but lies in 'point/gpis/seed-005'")


# 4. rows follow each trial's own config.json

def test_run_folders_with_different_settings_are_rows_of_their_own(tmp_path, capsys):
    out = tmp_path / "runs"
    base = ["run", "--task", "point", "--quiet", "--max-steps", "3", "--set", "figure=false",
            "--out", str(out)]
    assert main([*base, "--set", "gpis.zeta=0.9", "--set", "mppi.samples=32"]) == 0
    assert main([*base, "--set", "mppi.samples=64"]) == 0
    capsys.readouterr()
    assert main(["table", str(out)]) == 0
    md = capsys.readouterr().out
    assert "| point | gpis [gpis.zeta=0.9, max_steps=3, mppi.samples=32] | 1 |" in md
    assert "| point | gpis [max_steps=3, mppi.samples=64] | 1 |" in md


# 5. NaN / unstable physics ends the episode with status error; inf is refused

def _nan_after_two_steps(monkeypatch: pytest.MonkeyPatch) -> None:
    import numpy as np

    from online_gpis.tasks.point import PointEnv

    step = PointEnv.step

    def bad_step(self, action):
        obs, r, term, trunc, info = step(self, action)
        if self._t >= 2:
            obs = np.full(3, np.nan)
        return obs, r, term, trunc, info

    monkeypatch.setattr(PointEnv, "step", bad_step)


def test_a_nan_state_ends_the_run_with_status_error(tmp_path, capsys, monkeypatch):
    _nan_after_two_steps(monkeypatch)
    out = tmp_path / "runs"
    capsys.readouterr()
    assert main([*RUN, "--max-steps", "5", "--out", str(out)]) == 1
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "UnstableSimulation: step 2: the env's state is not finite" in err[0]
    (folder,) = out.iterdir()
    assert str(folder) in err[0]
    status = json.loads((folder / "status.json").read_text())
    assert status["status"] == "error" and "step 2: the env's state is not finite" in status["reason"]
    assert not (folder / "summary.json").exists()
    assert "UnstableSimulation" in (folder / "error.txt").read_text()


def test_a_sweep_whose_every_trial_fails_exits_1(tmp_path, capsys, monkeypatch):
    _nan_after_two_steps(monkeypatch)
    out = tmp_path / "res"
    capsys.readouterr()
    assert main([*SWEEP, "--trials", "2", "--set", "max_steps=5", "--out", str(out)]) == 1
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert err == [err[0]] and err[0].startswith("online-gpis sweep: error: all 2 trials failed")
    assert "the env's state is not finite" in err[0]
    s = json.loads((out / "point/gpis/seed-000/summary.json").read_text())
    assert s["status"] == "error" and "step 2: the env's state is not finite" in s["error"]


@pytest.mark.parametrize(
    "override",
    ["cost.alpha=inf", "cost.beta=.inf", "cost.c=-inf", "mppi.lambda_=inf", "gpis.prior_value=1e300",
     "gpis.lengthscale_bounds=[1e200,1e201]", "mppi.u_max=[inf,inf]", "gpis.zeta=nan"],
)
def test_non_finite_and_huge_numbers_are_refused(tmp_path, capsys, override):
    key = override.split("=")[0]
    _fails(capsys, ["config", "--task", "point", "--set", override], f"{key}")
    _fails(capsys, [*RUN, "--set", override, "--out", str(tmp_path / "runs")], "expected a finite number")
    assert not (tmp_path / "runs").exists()


def test_mujoco_instability_warnings_are_an_error():
    os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is first imported (the rope renders)
    import mujoco
    import numpy as np

    from online_gpis.sim_checks import MujocoWarnings, UnstableSimulation, raise_mujoco_warnings, watch_env

    xml = """<mujoco><worldbody><body><joint type="hinge"/><geom size="0.1" mass="1"/></body>
             </worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    watch = MujocoWarnings(model, data)
    mujoco.mj_step(model, data)
    watch.check(1)  # a healthy step passes, and is not changed
    data.qvel[:] = 1e300  # as an unstable time step leaves it
    mujoco.mj_step(model, data)
    with pytest.raises(UnstableSimulation, match=r"step 2: MuJoCo reports an unstable .*mjWARN_BADQVEL"):
        watch.check(2)
    with pytest.raises(UnstableSimulation, match="mjWARN_BADQVEL"):
        raise_mujoco_warnings(model, data)
    assert np.isfinite(data.qpos).all()  # MuJoCo reset itself: only its counter tells

    class Env:
        pass

    env = Env()
    env.model, env.data = model, data
    assert isinstance(watch_env(env), MujocoWarnings) and watch_env(object()) is None


# 6. a --layout run keeps its layout file

def test_layout_file_is_copied_with_its_hash_and_used_for_redrawing(tmp_path, capsys):
    import hashlib

    layout = tmp_path / "elsewhere" / "my_t.json"
    layout.parent.mkdir()
    layout.write_text(json.dumps(_T))
    sha = hashlib.sha256(layout.read_bytes()).hexdigest()
    out = tmp_path / "runs"
    argv = ["run", "--task", "peg-t", "--quiet", "--max-steps", "2", "--set", "mppi.samples=32",
            "--layout", str(layout), "--out", str(out)]
    assert main(argv) == 0
    (folder,) = out.iterdir()
    conf = json.loads((folder / "config.json").read_text())
    assert conf["layout_file"]["sha256"] == sha and conf["layout_file"]["copy"] == "layout/my_t.json"
    assert (folder / "layout" / "my_t.json").read_bytes() == layout.read_bytes()
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["files"]["layout/my_t.json"]["sha256"] == sha
    layout.unlink()  # moved away, or edited: the run folder redraws from its own copy
    assert main(["figures", str(out), "--trial", folder.name, "--out", str(tmp_path / "figs")]) == 0
    (folder / "layout" / "my_t.json").write_text(json.dumps(_layout(start=[0.2, 0.07])))
    _fails(capsys, ["table", str(out)], "layout/my_t.json has ")  # edited: the copy no longer checks


# 7. YAML input is size-limited and alias expansion refused

_BOMB = "\n".join(
    ["a: &a [x, x, x, x, x, x, x, x, x]"]
    + [f"{chr(98 + i)}: &{chr(98 + i)} [" + ", ".join([f"*{chr(97 + i)}"] * 9) + "]" for i in range(8)]
    + ["name: *i", "hole: [-0.04, 0.125]", "start: [0.15, 0.07]"]
)


def test_a_yaml_alias_bomb_is_refused_at_once(tmp_path, capsys):
    import time

    path = tmp_path / "bomb.yaml"
    path.write_text(_BOMB)
    assert len(_BOMB) < 600
    t0 = time.perf_counter()
    _fails(capsys, ["run", "--task", "peg-t", "--quiet", "--layout", str(path), "--out", str(tmp_path / "r")],
           "YAML aliases (*a) are not accepted")
    _fails(capsys, ["config", "--task", "point", "--set", "env.x=[&a [1, 1], [*a, *a]]"], "aliases")
    assert time.perf_counter() - t0 < 5 and not (tmp_path / "r").exists()


def test_oversized_layout_files_are_refused(tmp_path, capsys):
    walls = [{"centre": [0.5 + 0.001 * i, 0.5, 0.025], "size": [0.01, 0.01, 0.018]} for i in range(300)]
    many = tmp_path / "many.json"
    many.write_text(json.dumps(_layout() | {"boxes": walls}))
    _fails(capsys, ["run", "--task", "peg-t", "--quiet", "--layout", str(many), "--out", str(tmp_path / "r")],
           "300 boxes, more than the 200 accepted")
    big = tmp_path / "big.json"
    big.write_text(json.dumps(_layout()) + " " * 1_000_001)
    _fails(capsys, ["run", "--task", "peg-t", "--quiet", "--layout", str(big), "--out", str(tmp_path / "r")],
           "is larger than the 1000000 bytes accepted")
    assert not (tmp_path / "r").exists()


# 8. one line instead of a traceback

@pytest.mark.parametrize(
    ("task", "override", "match"),
    [
        ("point", "estimator=cdcpd", "estimator 'cdcpd' does not run on task 'point'"),
        ("peg-t", "estimator=cdcpd", "estimator 'cdcpd' does not run on task 'peg-t'"),
        ("point", "env={max_steps: 5}", "env.max_steps: set the step budget with max_steps"),
        ("peg-t", "env={max_steps: 5}", "env.max_steps: set the step budget with max_steps"),
        ("peg-t", "env={layout: x.yaml}", "unknown parameter(s) ['env.layout'] for PegConfig"),
        ("peg-t", "env={config: 3}", "unknown parameter(s) ['env.config'] for PegConfig"),
        ("point", "env.substeps=1", "unknown parameter(s) ['env.substeps'] for PointConfig"),
    ],
)
def test_bad_task_options_are_one_line(tmp_path, capsys, task, override, match):
    out = tmp_path / "runs"
    _fails(capsys, ["config", "--task", task, "--set", override], match)
    _fails(capsys, ["run", "--task", task, "--quiet", "--set", override, "--out", str(out)], match)
    assert not out.exists()


def _started_run(tmp_path: Path) -> tuple[subprocess.Popen[str], Path]:
    """A long point run in a subprocess, once its folder has appeared."""
    import signal
    import time

    def default_sigint() -> None:
        # a job started in the background by a non-interactive shell (`cmd &`, as CI runners
        # and nohup do) inherits SIGINT ignored, and Python then raises no KeyboardInterrupt:
        # the run's child gets the default disposition back, as in a terminal
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "online_gpis.cli", "run", "--task", "point", "--quiet",
         "--max-steps", "400", "--set", "mppi.samples=500", "--set", "env.goal=[0.0,0.9]",
         "--out", "runs"],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=default_sigint,
    )
    deadline = time.time() + 60
    while not list(tmp_path.glob("runs/*/steps.live.jsonl")) and time.time() < deadline:
        time.sleep(0.05)
    (folder,) = (tmp_path / "runs").iterdir()
    return proc, folder


@pytest.mark.parametrize(("sig", "rc", "line", "reason"), [
    (2, 130, "online-gpis run: interrupted", "interrupted (Ctrl-C / SIGINT)"),
    (15, 143, "online-gpis run: stopped by signal 15", "stopped (signal 15)"),
], ids=["sigint", "sigterm"])
def test_an_interrupted_run_is_marked_incomplete(tmp_path, capsys, sig, rc, line, reason):
    proc, folder = _started_run(tmp_path)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == rc and "Traceback" not in err, err
    assert err.strip().splitlines()[-1] == line
    status = json.loads((folder / "status.json").read_text())
    assert status["status"] == "incomplete" and status["reason"] == reason
    # table counts what finished and says how many folders it skipped
    assert main(["run", "--task", "point", "--quiet", "--max-steps", "2", *FAST,
                 "--out", str(tmp_path / "runs")]) == 0
    capsys.readouterr()
    assert main(["table", str(tmp_path / "runs")]) == 0
    said = "skipped 1 incomplete run folder(s) without summary.json (their status.json says why)"
    assert f"{said}, e.g. {folder}" in capsys.readouterr().err


@pytest.mark.parametrize("code", [130, 0, 2])
def test_a_caught_ctrl_c_in_a_string_exec_keeps_the_exit_status_under_dash_m(tmp_path, code):
    # a KeyboardInterrupt that ended a string exec (a library's lazily exec'd code, where Ctrl-C
    # can land) makes CPython's -m exit by SIGINT (-2) even once caught; the CLI keeps its status
    # and still runs the normal shutdown (atexit)
    (tmp_path / "probe.py").write_text(
        "import atexit\n"
        "import online_gpis.cli as cli\n"
        "atexit.register(print, 'probe: atexit ran')\n"
        "def main(argv=None):\n"
        "    try:\n"
        "        exec('raise KeyboardInterrupt')\n"
        "    except KeyboardInterrupt:\n"
        "        print('probe: interrupted', flush=False)\n"
        f"        return {code}\n"
        "cli.main = main\n"
        "cli.run_as_module()\n"
    )
    proc = subprocess.run([sys.executable, "-m", "probe"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == code, (proc.returncode, proc.stderr)
    assert proc.stdout == "probe: interrupted\nprobe: atexit ran\n"


def test_a_full_disk_names_the_folder_and_marks_it(tmp_path):
    import resource

    def limit() -> None:  # as `ulimit -f 30` (30 KiB per file): the figure does not fit
        resource.setrlimit(resource.RLIMIT_FSIZE, (30 * 1024, 30 * 1024))

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "online_gpis.cli", *RUN[:-2], "--set", "mppi.samples=32",
         "--set", "gpis.d_max=3000", "--out", "runs"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120, preexec_fn=limit,
    )
    (folder,) = (tmp_path / "runs").iterdir()
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert "File too large" in last and str(folder.name) in last
    status = json.loads((folder / "status.json").read_text())
    assert status["status"] == "error" and "File too large" in status["reason"]
    assert not (folder / "summary.json").exists()


# 10. the smaller ones

def test_observe_action_applied_needs_a_task_that_reports_it(capsys, tmp_path):
    err = _fails(capsys, ["run", "--task", "peg-t", "--max-steps", "2", "--quiet", "--set",
                          "observe_action=applied", "--out", str(tmp_path)], "observe_action='applied'")
    assert "does not report the control it applied" in err and not any(tmp_path.iterdir())
    _fails(capsys, ["config", "--task", "rope", "--set", "observe_action=executed"], "observe_action")


def test_env_options_of_the_peg_are_accepted(capsys):
    argv = ["config", "--task", "peg-t", "--set", "env.substeps=12", "--set", "env.sample_substep=3"]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["env"] == {"substeps": 12, "sample_substep": 3}


def test_sweep_checks_every_seed_and_its_executor_first(tmp_path, capsys):
    out = tmp_path / "res"
    _fails(capsys, [*SWEEP, "--trials", "2", "--first-seed", "4294967295", "--out", str(out)],
           "point/gpis: seed must be in [0, 2**32), got 4294967296")
    _fails(capsys, [*SWEEP, "--trials", "1", "--address", "10.0.0.1:6379", "--out", str(out)],
           "--address '10.0.0.1:6379' is only for --executor ray")
    _fails(capsys, [*SWEEP, "--trials", "1", "--executor", "ray", "--address", "127.0.0.1:1",
                    "--out", str(out)], "--address 127.0.0.1:1: nothing answers there")
    assert not out.exists()


def test_figures_of_a_missing_trial_write_nothing(tmp_path, capsys):
    out = tmp_path / "res"
    _sweep(out, 1)
    _fails(capsys, ["figures", str(out), "--trial", "point/gpis/seed-009"],
           "no finished trial 'point/gpis/seed-009'")
    assert not (out / "comparison.png").exists()


def test_point_options_that_cannot_work_are_refused(tmp_path, capsys):
    import gymnasium as gym
    import numpy as np

    import online_gpis
    from online_gpis.config import ConfigError

    out = tmp_path / "runs"
    for override, match in [
        ("video=true", "video: task 'point' cannot render a video"),
        ("env.goal=[0.0,0.08]", "env.goal (0.0, 0.08) is inside a wall"),
        ("mppi.u_max=[2,2]", "reach outside the env's action bounds"),
    ]:
        _fails(capsys, [*RUN, "--set", override, "--out", str(out)], match)
    assert not out.exists()
    online_gpis.register_envs()
    with pytest.raises(ConfigError, match="max_steps must be >= 1, got 0"):
        gym.make("online_gpis/Point-v0", max_steps=0)
    env = gym.make("online_gpis/Point-v0").unwrapped
    env.reset(seed=0)
    for shape in [(1, 2), (2, 1)]:
        with pytest.raises(ValueError, match="action must be 2 finite numbers"):
            env.step(np.zeros(shape))


def test_duplicate_trials_name_both_folders(tmp_path, capsys):
    out = tmp_path / "runs"
    for _ in range(2):
        assert main([*RUN, "--out", str(out)]) == 0
    a, b = sorted(p.name for p in out.iterdir())
    line = _fails(capsys, ["table", str(out)], "trial point/gpis/seed-000")
    assert f"is in both {out / a} and {out / b}" in line
