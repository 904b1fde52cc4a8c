"""scripts/episode_report.py on a small synthetic episode."""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

_SPEC = importlib.util.spec_from_file_location(
    "episode_report", Path(__file__).resolve().parents[1] / "scripts" / "episode_report.py"
)
er = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(er)

STEP_M = 0.03


def _nominal(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    out = x.copy()
    out[:, :2] += STEP_M * u
    return out


def _rows(contact: list[int], labels: list[float], gain: float = 1.0, track_off: float = 0.0) -> list[dict]:
    """A peg episode: the hand moves gain * step_m * u; the estimate is off by ``track_off`` in x."""
    rows, x = [], np.zeros(5)
    T = len(contact)
    for t, (c, lab) in enumerate(zip(contact, labels, strict=True), start=1):
        u = np.array([1.0, 0.0])
        x = x.copy()
        x[:2] += gain * STEP_M * u
        xe = x.copy()
        xe[0] += track_off
        rows.append({"t": str(t), **{f"x{i}": repr(float(v)) for i, v in enumerate(x)},
                     **{f"xe{i}": repr(float(v)) for i, v in enumerate(xe)},
                     "u0": "1.0", "u1": "0.0", "in_contact": str(c), "distance": repr(0.5 - 0.01 * t),
                     "success": "1" if t == T else "0", "min_label": repr(lab),
                     "est_event": "fallback" if t == 3 else "ok", "info_ik_clipped": "1" if t < 3 else "0"})
    return rows


def test_totals_name_the_contact_the_phantom_labels_the_tracker_and_the_model() -> None:
    contact = [0, 0, 1, 1, 0, 0, 0, 1]
    labels = [1.0, -0.2, 0.0, -1.0, 0.5, -0.1, 1.0, 1.0]
    a = er.analyse(_rows(contact, labels, gain=1.2, track_off=0.04), "peg-t", _nominal)
    assert a["steps"] == 8 and a["success"] and a["final_distance"] == pytest.approx(0.42)
    got = (a["contact_steps"], a["contact_stretches"], a["first_contact"], a["longest_contact"])
    assert got == (3, 2, 3, 2)
    # free steps: 1, 2, 6, 7 (5 follows a contact step); obstacle-labelled among them: 2 and 6
    assert (a["free_steps"], a["phantom_steps"], a["first_phantom"]) == (4, 2, 2)
    assert a["contact_obstacle_steps"] == 2  # steps 3 (label 0) and 4
    # the labels of the contact steps 3, 4, 8: 0, -1, 1 (their mean says how the walls read)
    assert (a["contact_label_sum"], a["contact_labelled_steps"]) == (0.0, 3)
    assert a["track_mean_m"] == pytest.approx(0.04) and a["track_lost_steps"] == 8
    assert a["estimator_events"] == {"fallback": 1} and a["clipped"] == {"IK alone": 2}
    # free transitions 1->2, 5->6, 6->7: the gain's 0.2 x 3 cm each
    assert a["model_transitions"] == 3 and a["model_mean_m"] == pytest.approx(0.2 * STEP_M)
    assert np.flatnonzero(~np.isnan(a["model_error"])).tolist() == [1, 5, 6]
    text = er.report(a, block=4)
    assert "SUCCESS after 8 steps, 42.0 cm from the goal" in text
    assert "phantom obstacles: 2 of 4 free-space steps (50.0 %) had an obstacle label, first at step 2" \
        in text
    assert "2 of the 3 contact steps did (mean label there +0.00)" in text
    assert "| 1-4 | 2 | 1 (2) | 46.0 | 40.0 | 6.0 |" in text and "| 5-8 | 1 | 1 (2) |" in text


def test_an_estimate_equal_to_the_state_is_the_simulators_and_cut_kinds_are_told_apart() -> None:
    rows = _rows([0, 0, 0], [1.0] * 3)
    for r in rows:
        r["info_workspace_clipped"] = r["info_ik_clipped"]  # the env's IK flag holds every cut
    assert er.analyse(rows, "peg-t", None)["track_error"] is None  # xe == x: estimator=true
    assert er.analyse(rows, "peg-t", None)["clipped"] == {"workspace": 2, "IK alone": 0}


def test_a_run_without_labels_or_estimate_says_so() -> None:
    rows = [{k: v for k, v in r.items() if not k.startswith("xe") and k != "min_label"}
            for r in _rows([0, 0, 0], [1.0] * 3)]
    a = er.analyse(rows, "peg-t", None)
    text = er.report(a)
    assert "(this method records no labels)" in text and "tracker: - (the simulator's state)" in text
    assert "nominal model" not in text


def test_cli_reads_a_folder_and_draws_the_timeline(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = _rows([0, 1, 1, 0, 0], [1.0, -1.0, -1.0, 1.0, -0.5], track_off=0.01)
    with (tmp_path / "steps.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (tmp_path / "summary.json").write_text(json.dumps({"task": "peg-t", "method": "gpis", "seed": 4}))
    assert er.main([str(tmp_path), "--no-model", "--figure", str(tmp_path / "r.png")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("peg-t / gpis / seed 4") and "figure:" in out
    assert (tmp_path / "r.png").stat().st_size > 10_000
    with pytest.raises(SystemExit, match="steps.csv not found"):
        er.main([str(tmp_path / "nowhere")])
    with pytest.raises(SystemExit, match="--block must be >= 1"):
        er.main([str(tmp_path), "--block", "0", "--no-model"])


@pytest.mark.parametrize(
    ("modes", "v_nom", "want"),
    [
        # left nominal at step 3 with a nominal speed: the stuck test is armed, one recovery
        (["nominal", "nominal", "local", "local", "recovery"], [0.02, 0.03, 0.03, 0.03, 0.03],
         "TAMPC modes: nominal 2, local 2, recovery 1 steps; first left nominal mode at step 3; "
         "1 recoveries; v_nom 30.0 mm per step"),
        # local from the first step (a world that disagrees with f everywhere): no v_nom, ever
        (["local"] * 5, [0.0] * 5,
         "first left nominal mode at step 1; 0 recoveries; v_nom 0.0 mm per step; 5 local steps "
         "with v_nom 0 (no nominal motion seen: the stuck test cannot fire)"),
    ],
)
def test_tampc_modes_say_when_the_stuck_test_is_disarmed(
    modes: list[str], v_nom: list[float], want: str
) -> None:
    rows = _rows([0] * 5, [1.0] * 5)
    entered = [m == "recovery" and (i == 0 or modes[i - 1] != "recovery") for i, m in enumerate(modes)]
    recoveries = np.cumsum(entered)
    for r, m, v, n in zip(rows, modes, v_nom, recoveries, strict=True):
        r.pop("min_label")
        r.update(mode=m, v_nom=repr(v), n_recoveries=str(int(n)))
    a = er.analyse(rows, "peg-t", None)
    assert a["tampc"]["counts"] == {k: modes.count(k) for k in ("nominal", "local", "recovery")}
    assert want in er.report(a)
    assert er.analyse(_rows([0] * 3, [1.0] * 3), "peg-t", None)["tampc"] is None  # not TAMPC
    assert "TAMPC modes" not in er.report(er.analyse(_rows([0] * 3, [1.0] * 3), "peg-t", None))


def test_the_plans_cost_terms_are_weighted_by_the_config_and_the_farthest_point_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = _rows([0, 0, 0, 0], [1.0] * 4)
    dist = [0.1, 0.4, 0.3, 0.2]
    for r, d, je in zip(rows, dist, [-1.0, -2.0, -3.0, -4.0], strict=True):
        r.update(distance=repr(d), cost_J_g="2.0", cost_J_o="100.0", cost_J_c="0.0", cost_J_e=repr(je))
    config = {"config": {"task": "peg-u", "cost": {"alpha": 0.003, "beta": 0.6}}}
    w = er.cost_weights(config)
    assert w == {"J_g": 1.0, "J_o": 0.003, "J_c": 1.0, "J_e": 0.6}
    a = er.analyse(rows, "peg-u", None, weights=w)
    assert (a["farthest"], a["farthest_step"]) == (0.4, 2)
    assert a["costs"]["J_e"] == pytest.approx([-0.6, -1.2, -1.8, -2.4])
    assert a["costs"]["J_o"] == pytest.approx([0.3] * 4)
    text = er.report(a, block=2)
    assert "farthest from the goal: 40.0 cm at step 2" in text
    assert "J_g +2, alpha J_o +0.3, J_c +0, beta J_e -1.5" in text
    assert "| J_g | alpha J_o | J_c | beta J_e |" in text
    assert text.rstrip().endswith("| +2 | +0.3 | +0 | -2.1 |")
    # unweighted without a config; a method without these columns (TAMPC's goal/trap) gets none
    assert er.analyse(rows, "peg-u", None)["costs"]["J_o"] == pytest.approx([100.0] * 4)
    assert er.analyse(_rows([0] * 3, [1.0] * 3), "peg-u", None, weights=w)["costs"] == {}
    # a term no step of a block holds (J_c before the GPIS has data) prints '-', not nan
    for r in rows[:2]:
        r["cost_J_c"] = ""
    assert "| +2 | +0.3 | - | -0.9 |" in er.report(er.analyse(rows, "peg-u", None, weights=w), block=2)
    # the CLI reads the weights from the folder's config.json
    with (tmp_path / "steps.csv").open("w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(rows)
    (tmp_path / "config.json").write_text(json.dumps(config))
    assert er.main([str(tmp_path), "--no-model"]) == 0
    assert "beta J_e -1.5" in capsys.readouterr().out


def test_pinned_contact_steps_and_the_drive_at_its_force_limit() -> None:
    rows = _rows([0, 1, 1, 1, 0, 0], [1.0, -1.0, -1.0, -1.0, 1.0, 1.0])
    # steps 3 and 4: in contact, and the hand does not move (held against a wall)
    for t in (2, 3):
        rows[t].update({k: rows[1][k] for k in ("x0", "x1", "x2")})
    j_c = [0, 1000, 999.9998, 500, 0, 0]
    for r, f, jc in zip(rows, [3.0, 10.0, 10.0, 10.0, 10.0, 9.5], j_c, strict=True):
        r.update(x3=repr(f), x4=repr(-f / 2), cost_J_c=repr(float(jc)))
    a = er.analyse(rows, "peg-t", None, collision_c=1000.0)
    assert (a["pinned_steps"], a["longest_pinned"]) == (2, 2)
    assert np.flatnonzero(a["pinned"]).tolist() == [2, 3]
    assert a["pinned_colliding"] == 1  # step 3's J_c is c (float32 rounding); step 4's 500 is not
    assert a["pinned_force_at_limit"] == 2  # x3 = 10 N on both
    # free steps 1 and 6 (5 follows contact): x3 3 and 9.5, x4 1.5 and 4.75: none at 10 N
    assert (a["force_values"], a["force_at_limit"]) == (4, 0)
    assert a["force_sum"] == pytest.approx(3.0 + 1.5 + 9.5 + 4.75)
    rows[5].update(x3="-10.0")
    assert er.analyse(rows, "peg-t", None)["force_at_limit"] == 1  # |x3| = the limit
    assert er.analyse(rows, "peg-t", None)["pinned_colliding"] is None  # no c: not counted
    text = er.report(a)
    assert ("pinned: 2 of the 3 contact steps moved less than 0.1 mm, longest stretch 2 steps; "
            "J_c >= c on 1 of them; the force at the drive's cap on 2") in text
    assert "drive force at its cap: 0 of 4 free-space values (0.0 %; x3, x4; mean 4.69 N)" in text
    assert er._drive_force_limit(rows, "rope", np.ones(6, dtype=bool), np.ones(6, dtype=bool)) == {}


def test_a_step_that_leaves_contact_unmoved_is_not_pinned() -> None:
    # steps 2-3 in contact, step 4 out of it: the hand stays put from 2 to 3 and from 3 to 4
    rows = _rows([0, 1, 1, 0], [1.0] * 4)
    for t in (2, 3):
        rows[t].update({k: rows[1][k] for k in ("x0", "x1", "x2")})
    assert np.flatnonzero(er.analyse(rows, "peg-t", None)["pinned"]).tolist() == [2]


def _write_run(run: Path, rows: list[dict], method: str, seed: int) -> str:
    run.mkdir()
    with (run / "steps.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (run / "summary.json").write_text(json.dumps({"task": "peg-t", "method": method, "seed": seed}))
    (run / "config.json").write_text(json.dumps({"config": {"task": "peg-t", "cost": {"c": 1000.0}}}))
    return str(run)


def test_several_runs_give_a_line_each_and_the_pooled_totals(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    runs = []
    for i, contact in enumerate(([0, 1, 1, 0], [0, 0, 0, 0])):
        rows = _rows(contact, [1.0, -1.0, 0.5, -0.5])
        for r, f in zip(rows, [2.0, 10.0, 10.0, 4.0], strict=True):
            r.update(x3=repr(f), x4="1.0", cost_J_c="1000.0")
        runs.append(_write_run(tmp_path / f"seed-{i}", rows, "gpis", i))
    # a run without labels (TAMPC): its steps count, its free steps not among the labelled ones
    tampc = [{k: v for k, v in r.items() if k != "min_label"} for r in _rows([0, 0, 1, 1], [1.0] * 4)]
    for r in tampc[2:]:
        r.update({k: tampc[1][k] for k in ("x0", "x1", "x2")})
    runs.append(_write_run(tmp_path / "tampc", tampc, "tampc", 0))
    assert er.main([*runs, "--no-model"]) == 0
    out = capsys.readouterr().out
    assert f"| {runs[0]} | success | 4 | 2 | 0 | 0 (1) | -0.25 | 49.0 |" in out
    assert f"| {runs[1]} | success | 4 | 0 | 0 | 2 (4) | - | 49.0 |" in out
    assert f"| {runs[2]} | success | 4 | 2 | 2 | - | - | 49.0 |" in out
    # pinned: the TAMPC run's steps 3 and 4 (no J_c there: not among the J_c counts' steps);
    # labelled free steps: seed 0's step 1, seed 1's four (obstacle labels on its steps 2, 4);
    # contact steps with labels: seed 0's 2 and 3 (labels -1 and 0.5); the force: seed 0's free
    # step (2 N, 1 N), seed 1's four (x3 2, 10, 10, 4 N; x4 1 N) and TAMPC's two (0 N): 33 N / 14
    assert out.rstrip().endswith(
        "pooled: 3/3 succeeded; 12 steps; pinned: 2 of 4 (50.0 %) of the contact steps, the force at "
        "the drive's cap on 0 of 2 (0.0 %); phantom: 2 of 5 (40.0 %) of the free-space steps (the 2 "
        "runs with labels); obstacle labels on 1 of 2 (50.0 %) of the contact steps (the 2 runs with "
        "labels), mean label there -0.25; drive force at its cap: 2 of 14 (14.3 %) of the free-space "
        "values (mean 2.36 N)")
    with pytest.raises(SystemExit, match="give one run folder"):
        er.main([*runs, "--no-model", "--figure", str(tmp_path / "f.png")])
    assert er.pooled([]) == {"episodes": 0, "successes": 0}
    (tmp_path / "bare").mkdir()
    (tmp_path / "bare" / "steps.csv").write_text((tmp_path / "tampc" / "steps.csv").read_text())
    with pytest.raises(SystemExit, match="names no task"):
        er.main([str(tmp_path / "bare"), "--no-model"])


def test_tools_behind_their_command_and_the_robot_on_the_hook() -> None:
    """The rope's tool lag (info_track_error_m above TOOL_LAG_M) is counted, with the steps the
    rope was on the hook; a run that records info_robot_hook_contact also gets the robot's."""
    contact = [0, 0, 0, 1, 1, 0]
    rows = _rows(contact, [1.0] * 6)
    for r, lag in zip(rows, [0.01, 0.02, 0.3, 0.5, 0.04, 0.2], strict=True):
        r["info_track_error_m"] = repr(lag)
    a = er.analyse(rows, "peg-t", None)
    assert (a["tool_lag_steps"], a["tool_lag_with_contact"], a["tool_lag_max_m"]) == (3, 1, 0.5)
    assert "robot_contact_steps" not in a
    text = er.report(a, block=3)
    assert ("tools more than 5 cm behind their command: 3 steps (1 with the rope on the hook), largest "
            "50.0 cm; the robot's own hook contacts are not recorded") in text
    assert "| tool lag > 5 cm |" in text
    assert [ln.rsplit("|", 2)[-2].strip() for ln in text.splitlines() if ln.startswith(("| 1-3", "| 4-6"))] \
        == ["1", "2"]
    for r, on in zip(rows, [0, 0, 1, 1, 0, 1], strict=True):
        r["info_robot_hook_contact"] = str(on)
    b = er.analyse(rows, "peg-t", None)
    assert b["robot_contact_steps"] == 3 and "robot on the hook: 3 steps" in er.report(b)
    # pooled: lag counts summed, the robot's only over the runs that record it
    t = er.pooled([a, b])
    assert (t["tool_lag_steps"], t["tool_lag_with_contact"], t["robot_contact_steps"]) == (6, 2, 3)
    assert "tools more than 5 cm behind their command on 6 steps (2 with the rope on the hook), robot " \
        "on the hook on 3" in er.summary_table([a, b], ["a", "b"])
    # a run without the column (the peg's) reports nothing of it
    assert "tool_lag_steps" not in er.analyse(_rows(contact, [1.0] * 6), "peg-t", None)


def test_a_void_run_is_named_and_left_out_of_the_pooled_totals(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A folder whose status.json says error (no steps.csv: the simulation went unstable) is
    refused alone with its reason, and skipped by name among several."""
    good = tmp_path / "seed-000"
    good.mkdir()
    rows = _rows([0, 1, 0], [1.0, -1.0, 1.0])
    with (good / "steps.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (good / "summary.json").write_text(json.dumps({"task": "peg-t", "method": "gpis", "seed": 0}))
    void = tmp_path / "seed-001"
    void.mkdir()
    reason = {"status": "error", "reason": "UnstableSimulation: step 361"}
    (void / "status.json").write_text(json.dumps(reason))
    with pytest.raises(SystemExit, match="is void, its episode ended in an error: UnstableSimulation"):
        er.main([str(void), "--no-model"])
    assert er.main([str(good), str(void), "--no-model"]) == 0
    out = capsys.readouterr().out
    assert f"skipped {void}: void" in out and "pooled: 1/1 succeeded" in out
    with pytest.raises(SystemExit, match="every run folder given is void"):
        er.main([str(void), str(void), "--no-model"])


def test_only_an_error_status_is_void(tmp_path) -> None:
    """records.void_reason, shared by episode_report and the rope replay: status error (an
    unstable simulation) is void; a folder still running, stopped by a signal, or without a
    status is not."""
    from online_gpis.experiments.records import void_reason

    assert void_reason(tmp_path) is None
    for status, reason in (("running", None), ("incomplete", "stopped (signal 15)")):
        (tmp_path / "status.json").write_text(json.dumps({"status": status, "reason": reason}))
        assert void_reason(tmp_path) is None
    (tmp_path / "status.json").write_text("{broken")
    assert void_reason(tmp_path) is None
    (tmp_path / "status.json").write_text(json.dumps({"status": "error", "reason": "UnstableSimulation"}))
    assert void_reason(tmp_path) == "UnstableSimulation"
    (tmp_path / "status.json").write_text(json.dumps({"status": "error"}))
    assert void_reason(tmp_path) == "error (no reason recorded)"
