"""Replaying a rope run's actions (experiments/rope_replay.py, scripts/replay_contacts.py)."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is first imported

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("mujoco")

from online_gpis.config import ConfigError, to_dict  # noqa: E402
from online_gpis.experiments.rope_replay import ReplayDiverged, replay_hook_contacts  # noqa: E402
from online_gpis.experiments.run import make_config  # noqa: E402
from online_gpis.tasks.rope.env import RopeEnv  # noqa: E402
from online_gpis.tasks.rope.room import rope_config  # noqa: E402

_SPEC = importlib.util.spec_from_file_location(
    "replay_contacts", Path(__file__).resolve().parents[2] / "scripts" / "replay_contacts.py"
)
rc = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(rc)

#: the left tool over the hook's arm and then down onto it (the rope catches on the hook first)
WAYPOINTS = ([0.6, 0.3, 0.95], [0.6, 0.0, 0.95], [0.75, 0.0, 0.95], [0.75, 0.0, 0.80])


def _write_run(folder: Path, seed: int = 0) -> list[dict]:
    """A rope run folder (config.json, steps.csv) of a scripted episode; returns its infos."""
    cfg = make_config("rope", "gpis", seed=seed)
    env = RopeEnv(rope_config(cfg))
    rows, infos = [], []
    try:
        env.reset(seed=seed)
        t = 0
        for goal in WAYPOINTS:
            for _ in range(20):
                u = np.zeros((2, 3))
                u[0] = np.clip(np.array(goal) - env.commanded_tools[0], -0.02, 0.02)
                obs, _, _, _, info = env.step(u.ravel())
                t += 1
                infos.append(info)
                rows.append({"t": t, **{f"x{i}": repr(float(v)) for i, v in enumerate(obs)},
                             **{f"u{i}": repr(float(v)) for i, v in enumerate(u.ravel())},
                             "in_contact": int(info["in_contact"]), "min_label": "-1.0",
                             "info_track_error_m": repr(info["track_error_m"])})
    finally:
        env.close()
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"config": to_dict(cfg), "git_sha": "test"}))
    with (folder / "steps.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return infos


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[Path, list[dict]]:
    folder = tmp_path_factory.mktemp("replay") / "seed-000"
    return folder, _write_run(folder)


def test_replay_reproduces_the_run_and_reads_the_robot_on_the_hook(run):
    folder, infos = run
    c = replay_hook_contacts(folder)
    assert c.max_deviation == 0.0 and len(c.t) == len(infos)
    np.testing.assert_array_equal(c.rope_hook, [i["in_contact"] for i in infos])
    np.testing.assert_array_equal(c.robot_hook, [i["robot_hook_contact"] for i in infos])
    np.testing.assert_array_equal(c.tool_lag, [i["track_error_m"] for i in infos])
    np.testing.assert_array_equal(c.rope_substeps, [i["rope_hook_substeps"] for i in infos])
    np.testing.assert_array_equal(c.robot_substeps, [i["robot_hook_substeps"] for i in infos])
    assert (c.robot_substeps[c.robot_hook] > 0).all() and (c.rope_substeps[c.rope_hook] > 0).all()
    # the scripted tool lands on the hook's arm: the robot's contacts are read, the rope's too
    assert c.robot_hook[-10:].all() and not c.robot_hook[:20].any()
    assert ("robot/left/tool", "hook/arm") in c.touching[-1]
    rope_on_arm = [who for step in c.touching for who, geom in step if geom == "hook/arm"]
    assert any(who.startswith("rope/link") for who in rope_on_arm)
    # pressed on the hook, the tool lags its command by centimetres
    assert c.tool_lag[-1] > 0.02 > c.tool_lag[:20].max()


def test_replay_names_the_step_where_it_parts_from_the_record(run, tmp_path):
    folder, _ = run
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "config.json").write_text((folder / "config.json").read_text())
    rows = list(csv.DictReader((folder / "steps.csv").open()))
    rows[9]["x5"] = repr(float(rows[9]["x5"]) + 1e-3)
    with (bad / "steps.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    with pytest.raises(ReplayDiverged, match="at step 10 by 0.001"):
        replay_hook_contacts(bad)
    assert replay_hook_contacts(bad, tol=2e-3).max_deviation == pytest.approx(1e-3)


def test_replay_rejects_what_is_not_a_rope_run(tmp_path):
    with pytest.raises(ConfigError, match="no config.json"):
        replay_hook_contacts(tmp_path)
    (tmp_path / "steps.csv").write_text("t,u0\n1,0.0\n")
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(ConfigError, match="config.json is damaged"):
        replay_hook_contacts(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps({"config": to_dict(make_config("peg-t"))}))
    with pytest.raises(ConfigError, match="only rope runs replay"):
        replay_hook_contacts(tmp_path)


def test_the_script_reports_one_run_and_pools_several(run, tmp_path, capsys):
    folder, infos = run
    assert rc.main([str(folder), "--block", "20"]) == 0
    out = capsys.readouterr().out
    n_robot = sum(i["robot_hook_contact"] for i in infos)
    assert f"robot on the hook: {n_robot} steps in 1 stretch(es)" in out
    assert "robot/left/tool on hook/arm" in out and "| 61-80 |" in out
    assert "rope links on the hook (steps): link" in out
    # the timeline names the span of rope links on the hook per block ("-" where none is)
    rows = {ln.split("|")[1].strip(): ln.split("|")[4].strip() for ln in out.splitlines()
            if ln.startswith("| ") and "-" in ln.split("|")[1]}
    assert rows["1-20"] == "-" and rows["61-80"] != "-"
    # every step is labelled; the record's free space holds the robot's hook steps, the replay's not
    contact = np.array([i["in_contact"] for i in infos], dtype=bool)
    free = sum(not contact[t] and not (t > 0 and contact[t - 1]) for t in range(len(infos)))
    touch = contact | np.array([i["robot_hook_contact"] or i["robot_hook_substeps"] > 0
                                or i["rope_hook_substeps"] > 0 for i in infos])
    free2 = sum(not touch[t] and not (t > 0 and touch[t - 1]) for t in range(len(infos)))
    assert free2 < free
    assert (f"free-space steps labelled obstacle (robustness_table): {free} of {free} as recorded; "
            f"{free2} of {free2} with the replay's contacts") in out
    assert rc.main([str(folder), str(folder)]) == 0
    out = capsys.readouterr().out
    assert (f"free-space steps labelled obstacle: {2 * free} of {2 * free} (100.0 %) as recorded; "
            f"{2 * free2} of {2 * free2} (100.0 %)") in out
    assert (f"pooled: 2 runs, 2 with the robot on the hook; {2 * len(infos)} steps; "
            f"robot on the hook {2 * n_robot}") in out
    with pytest.raises(SystemExit, match="no config.json"):
        rc.main([str(tmp_path)])


def test_a_void_run_replays_from_its_live_records_and_names_its_error(run, tmp_path, capsys):
    folder, infos = run
    void = tmp_path / "void"
    void.mkdir()
    (void / "config.json").write_text((folder / "config.json").read_text())
    rows = list(csv.DictReader((folder / "steps.csv").open()))[:30]
    with (void / "steps.live.jsonl").open("w") as fh:  # as run.py writes it: numbers, one row a line
        for r in rows:
            fh.write(json.dumps({k: (int(v) if k in ("t", "in_contact") else float(v))
                                 for k, v in r.items()}) + "\n")
    reason = "UnstableSimulation: step 31: MuJoCo reports an unstable simulation"
    # without status.json saying error, the folder is a killed run, not a void one
    with pytest.raises(ConfigError, match="no steps.csv"):
        replay_hook_contacts(void)
    (void / "status.json").write_text(json.dumps({"status": "error", "reason": reason}))
    c = replay_hook_contacts(void)
    assert c.void == reason and c.max_deviation == 0.0 and len(c.t) == 30
    np.testing.assert_array_equal(c.robot_hook, [i["robot_hook_contact"] for i in infos[:30]])
    assert replay_hook_contacts(folder).void is None
    assert rc.main([str(void)]) == 0
    out = capsys.readouterr().out
    assert f"void run: the step after step 30 raised ({reason})" in out
    assert "replayed 30 steps" in out
    assert rc.main([str(void), str(folder)]) == 0
    assert "void (void) | 30 |" in capsys.readouterr().out
