"""scripts/robustness_table.py on small synthetic run folders and trials CSVs."""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

_SPEC = importlib.util.spec_from_file_location(
    "robustness_table", Path(__file__).resolve().parents[1] / "scripts" / "robustness_table.py"
)
rt = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(rt)

STEP_M = 0.03


def _nominal(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """A stand-in peg model: the hand moves by step_m * u, the rest stays."""
    out = x.copy()
    out[:, :2] += STEP_M * u
    return out


def _steps(gain: float, contact: list[int], labels: list[float]) -> list[dict[str, str]]:
    """steps.csv rows of a peg run whose hand really moves gain * step_m * u."""
    rows, x = [], np.zeros(5)
    for t, (c, lab) in enumerate(zip(contact, labels, strict=True), start=1):
        u = np.array([1.0, 0.5]) if t % 2 else np.array([-0.5, 1.0])
        x = x.copy()
        x[:2] += gain * STEP_M * u
        rows.append({"t": str(t), **{f"x{i}": repr(float(v)) for i, v in enumerate(x)},
                     "u0": repr(float(u[0])), "u1": repr(float(u[1])), "in_contact": str(c),
                     "success": "0", "min_label": repr(lab)})
    return rows


def test_one_step_error_is_the_gain_error_on_free_transitions_only() -> None:
    rows = _steps(1.2, [0, 0, 0, 1, 0, 0], [1.0] * 6)
    err = rt.one_step_errors(rows, _nominal, 1)
    # free transitions: 1->2, 2->3, 5->6 (those touching the contact step 4 are left out)
    assert err.shape == (3,)
    u_next = [np.array([-0.5, 1.0]), np.array([1.0, 0.5]), np.array([-0.5, 1.0])]
    np.testing.assert_allclose(err, [0.2 * STEP_M * np.linalg.norm(u) for u in u_next])
    assert rt.one_step_errors(_steps(1.0, [0] * 4, [1.0] * 4), _nominal, 1).max() < 1e-12


def test_free_space_obstacle_labels_count_steps_out_of_contact() -> None:
    rows = _steps(1.0, [0, 0, 1, 0, 0, 0], [1.0, -0.5, -1.0, -0.2, 0.0, 0.7])
    # free steps: 1, 2, 5, 6 (3 is in contact, 4 follows it); labelled obstacle: 2 and 5 (<= 0)
    assert rt.free_space_labels(rows) == (2, 4)
    assert rt.free_space_labels(rows, threshold=-0.6) == (0, 4)
    assert rt.free_space_labels([{k: v for k, v in r.items() if k != "min_label"} for r in rows]) == (0, 0)


def test_the_robots_own_hook_contacts_are_contact_where_recorded() -> None:
    """info_robot_hook_contact (the rope's arms on the hook) takes a step out of free space like
    in_contact: step 5 below, so steps 5 and 6 are no longer free; rows without the column (the
    runs made before it) read in_contact alone."""
    rows = _steps(1.0, [0, 0, 1, 0, 0, 0], [1.0, -0.5, -1.0, -0.2, 0.0, 0.7])
    assert rt.in_contact(rows).tolist() == [False, False, True, False, False, False]
    for r, on in zip(rows, [0, 0, 0, 0, 1, 0], strict=True):
        r["info_robot_hook_contact"] = str(on)
    assert rt.in_contact(rows).tolist() == [False, False, True, False, True, False]
    assert rt.free_space_labels(rows) == (1, 2)  # free: 1, 2; labelled obstacle: 2
    assert rt.one_step_errors(rows, _nominal, 1).shape == (1,)  # only 1->2 is free now


def test_a_touch_inside_a_step_is_contact_where_recorded() -> None:
    """info_rope_hook_substeps / info_robot_hook_substeps (substeps of the step on the hook) take
    a step out of free space even when its end is clear: a brush with the hook between two step
    ends."""
    rows = _steps(1.0, [0, 0, 0, 0, 0, 0], [1.0, -0.5, -1.0, -0.2, 0.0, 0.7])
    assert rt.free_space_labels(rows) == (4, 6)
    for r, rope, robot in zip(rows, [0, 0, 7, 0, 0, 0], [0, 0, 0, 0, 0, 3], strict=True):
        r["info_rope_hook_substeps"], r["info_robot_hook_substeps"] = str(rope), str(robot)
    assert rt.in_contact(rows).tolist() == [False, False, True, False, False, True]
    assert rt.free_space_labels(rows) == (2, 3)  # free: 0, 1, 4; labelled obstacle: 1, 4


def test_an_error_trial_is_void_and_left_out_of_every_statistic() -> None:
    """A trial whose status is error (an unstable simulation: no steps, no outcome) is counted
    as void beside the rate, out of the rate, the steps and the pairing; a robustness_trials.csv
    written before the status column reads every trial as ok."""
    def rec(seed: int, success: bool, variant: str = "", status: str = "ok") -> dict:
        ok = status == "ok"
        row = {"task": "rope", "method": "gpis", "seed": seed, "variant": variant, "status": status,
               "success": success if ok else None, "steps": 100 + seed if ok else None}
        return rt.trial_record(row, None, None, 0.0)

    drop = "env.frame_drop_p=0.2"
    nominal = [rec(s, True) for s in range(3)]
    shifted = [rec(0, True, drop), rec(1, False, drop), rec(2, False, drop, status="error")]
    assert shifted[2]["status"] == "error" and not shifted[2]["success"] and shifted[2]["steps"] == 0
    rows = {r["condition"]: r for r in rt.summarise(nominal + shifted)}
    r = rows[drop]
    assert (r["trials"], r["successes"], r["void"]) == (2, 1, 1)
    assert sorted(r["paired"]["seeds"]) == [0, 1] and r["steps_mean"] == 100.0
    text = rt.markdown(list(rows.values()))
    assert "1/2 [" in text and "+ 1 void" in text and "A *void* trial ended in an error" in text
    assert rows[rt.NOMINAL]["void"] == 0
    old = {k: "" if v is None else str(v) for k, v in nominal[0].items() if k != "status"}
    assert rt._typed(old)["status"] == "ok"


def test_phantom_reads_the_methods_own_region() -> None:
    surface = {"region": "L0", "L": {"phantom_m3": 1.0}, "L0": {"phantom_m3": 2e-6}}
    assert rt.phantom({"surface": surface}) == pytest.approx(2.0)
    planar = json.dumps({"region": "L", "L": {"phantom_m2": 3e-4}})
    assert rt.phantom({"surface": planar}) == pytest.approx(3.0)
    assert rt.phantom({}) is None and rt.phantom({"surface": ""}) is None


def _trials_csv(path: Path, rows: list[tuple[str, int, bool, int, str]]) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["key", "task", "method", "seed", "status", "success", "steps", "overrides"])
        for method, seed, ok, steps, ov in rows:
            w.writerow([f"peg-t/{method}/{seed}", "peg-t", method, seed, "ok", ok, steps, ov])
    return path


def test_tables_from_trials_csvs_pair_each_condition_with_the_nominal_seeds(tmp_path: Path) -> None:
    nominal = _trials_csv(tmp_path / "nominal.csv", [("gpis", s, True, 100 + s, "[]") for s in range(4)])
    gain = _trials_csv(tmp_path / "gain.csv", [("gpis", s, s != 1, 110 + s, '["env.command_gain=1.2"]')
                                               for s in range(4)])
    out = tmp_path / "out"
    assert rt.main([str(nominal), str(gain), "--out", str(out)]) == 0
    md = (out / "robustness.md").read_text()
    assert "### peg-t" in md
    assert "| nominal | gpis | 4/4 [0.51, 1.00] | 101.5 ± 2.1 | - | - | - | - |" in md
    line = next(x for x in md.splitlines() if x.startswith("| env.command_gain=1.2 | gpis |"))
    assert "3/4 [" in line and "only nominal 1, only this 0 (McNemar p 1)" in line
    assert "steps +10.0" in line
    # the per-trial file reads back into the same tables
    again = rt.summarise(rt.read_sources([out / "robustness_trials.csv"]))
    assert rt.markdown(again) == md


def _run_folder(root: Path, seed: int, gain: float, overrides: list[str]) -> None:
    """A finished peg-t/gpis run folder, sealed as a sweep writes it."""
    from online_gpis.config import to_dict
    from online_gpis.experiments.run import make_config
    try:  # the run-folder format's module (experiments/records.py, being split out of these two)
        from online_gpis.experiments.records import file_manifest, write_summary
    except ImportError:
        from online_gpis.experiments.sweep import write_summary
        from online_gpis.experiments.table import file_manifest

    folder = root / "peg-t" / "gpis" / f"seed-{seed:03d}"
    folder.mkdir(parents=True)
    cfg = make_config("peg-t", "gpis", seed, overrides)
    (folder / "config.json").write_text(json.dumps({"config": to_dict(cfg)}))
    rows = _steps(gain, [0, 0, 0, 1, 0, 0], [1.0, 1.0, -0.5, 0.0, 1.0, 1.0])
    with (folder / "steps.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    summary = {"task": "peg-t", "method": "gpis", "seed": seed, "success": False, "steps": len(rows),
               "surface": {"region": "L", "L": {"phantom_m2": 1e-4 * (seed + 1)}}}
    summary["files"] = file_manifest(folder)
    write_summary(folder / "summary.json", summary)


def test_run_folders_give_the_models_error_and_the_labels(tmp_path: Path) -> None:
    for seed in (0, 1):
        _run_folder(tmp_path / "nominal", seed, 1.0, [])
        _run_folder(tmp_path / "gain", seed, 1.2, ["env.command_gain=1.2"])
    recs = rt.read_sources([tmp_path / "nominal", tmp_path / "gain"], models={"peg-t": _nominal})
    assert {r["condition"] for r in recs} == {"nominal", "env.command_gain=1.2"}
    rows = {r["condition"]: r for r in rt.summarise(recs)}
    assert rows["nominal"]["error_mm"] == pytest.approx(0.0, abs=1e-9)
    # the gain's error: 0.2 x 3 cm x |u| over the 3 free transitions of each run
    expect = 1e3 * 0.2 * STEP_M * np.mean([np.linalg.norm([-0.5, 1.0]), np.linalg.norm([1.0, 0.5]),
                                           np.linalg.norm([-0.5, 1.0])])
    assert rows["env.command_gain=1.2"]["error_mm"] == pytest.approx(expect)
    # free steps 1, 2, 3, 6 per run (4 in contact, 5 after it); labelled obstacle: step 3
    assert rows["nominal"]["free_obstacle_share"] == pytest.approx(0.25)
    assert rows["nominal"]["phantom_median"] == pytest.approx(1.5)
    assert rows["env.command_gain=1.2"]["paired"]["seeds"] == [0, 1]
    with pytest.raises(ValueError, match="comes from"):
        rt.read_sources([tmp_path / "nominal", tmp_path / "nominal"], models={"peg-t": _nominal})


def _row(task: str, cond: str, method: str, k: int, n: int) -> dict:
    lo, hi = rt.wilson_interval(k, n)
    return {"task": task, "condition": cond, "method": method, "successes": k, "trials": n,
            "success_lo": lo, "success_hi": hi}


def test_figure_puts_the_nominal_condition_at_each_settings_default(tmp_path: Path) -> None:
    rows = [_row("rope", "nominal", "gpis", 9, 10), _row("rope", "env.link_mass_scale=2", "gpis", 4, 10),
            _row("rope", "env.link_mass_scale=0.5", "gpis", 8, 10),
            _row("rope", "env.depth_noise.model=kinect", "gpis", 6, 10),
            _row("rope", "env.frame_drop_p=0.2, env.link_mass_scale=2", "gpis", 1, 10),
            _row("rope", "env.link_mass_scale=1", "gpis", 7, 10),  # the default itself (old rows)
            _row("rope", "env.depth_noise.model=none", "gpis", 7, 10)]
    defaults = {"env.link_mass_scale": "1.0", "env.depth_noise.model": "none"}
    panels = {p["key"]: p for p in rt.figure_panels(rows, lambda task, key: defaults[key])}
    assert set(panels) == {"env.link_mass_scale", "env.depth_noise.model"}  # two settings: left out
    mass = panels["env.link_mass_scale"]
    assert mass["numeric"] and mass["x"] == [1.0, 0.5, 2.0]
    assert [(x, r) for x, r, _, _ in mass["series"]["gpis"]] == [(0.5, 0.8), (1.0, 0.9), (2.0, 0.4)]
    noise = panels["env.depth_noise.model"]
    assert not noise["numeric"] and noise["labels"] == ["none", "kinect"]
    assert [(x, r) for x, r, _, _ in noise["series"]["gpis"]] == [(0.0, 0.9), (1.0, 0.6)]
    out = rt.plot(rows, tmp_path / "r.png", lambda task, key: defaults[key])
    assert out is not None and out.stat().st_size > 10_000
    (tmp_path / "none.png").write_bytes(b"an older figure")
    assert rt.plot([_row("rope", "nominal", "gpis", 9, 10)], tmp_path / "none.png") is None
    assert not (tmp_path / "none.png").exists()


def test_the_defaults_come_from_the_tasks_config() -> None:
    assert float(rt.default_value("rope", "env.link_mass_scale")) == 1.0
    assert float(rt.default_value("peg-t", "env.command_gain")) == 1.0
    assert float(rt.default_value("rope", "env.hook_friction")) == pytest.approx(0.8)
    assert rt.default_value("peg-i", "env.no_such_option") == "default"


def test_seeds_keeps_the_first_ten_of_a_longer_row(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = _trials_csv(tmp_path / "nominal.csv", [("gpis", s, s < 10, 100, "[]") for s in range(30)])
    assert rt.main([str(rows), "--seeds", "0-9"]) == 0
    assert "| nominal | gpis | 10/10 [" in capsys.readouterr().out
    assert rt.main([str(rows)]) == 0
    assert "| nominal | gpis | 10/30 [" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        rt.main([str(rows), "--seeds", "9-0"])
    assert "last is below the first" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        rt.main([str(rows), "--seeds", "3-"])
    assert "seeds must be A-B or A" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="no finished trials with seeds 40-49 in"):
        rt.main([str(rows), "--seeds", "40-49"])


def test_free_space_labels_split_by_clipped_commands() -> None:
    rows = _steps(1.0, [0, 0, 0, 0, 0, 0], [-1.0, -1.0, 1.0, -1.0, 1.0, 1.0])
    for t, r in enumerate(rows):
        r["info_workspace_clipped"] = "1" if t < 3 else "0"
    assert rt.free_space_labels(rows) == (3, 6)
    assert rt.free_space_labels(rows, only_clipped=True) == (2, 3)
    rec = rt.trial_record({"task": "peg-t", "method": "gpis", "seed": 0, "success": False, "steps": 6},
                          None, None, 0.0)
    rec.update(free_steps=6, free_obstacle_steps=3, free_clipped_steps=3, free_clipped_obstacle_steps=2)
    md = rt.markdown(rt.summarise([rec]))
    assert "50.0 % of 6 (clipped 66.7 % of 3, others 33.3 % of 3)" in md
    # a trial that does not know its cuts (an older file) stays out of the split, not "others"
    old = dict(rec, seed=1, free_steps=10, free_obstacle_steps=0, free_clipped_steps="",
               free_clipped_obstacle_steps="")
    md = rt.markdown(rt.summarise([rec, old]))
    assert "18.8 % of 16 (clipped 66.7 % of 3, others 33.3 % of 3)" in md
    # a steps.csv without the cut flags records them as unknown
    assert rt.trial_record({"task": "peg-t", "method": "gpis", "seed": 0, "success": False, "steps": 6},
                           None, None, 0.0)["free_clipped_steps"] == ""
