"""The run's watchers only read: surface recovery (summary.json "surface", steps.csv every k) and
the steps of a run are the same with the metric on, off and every step."""

from __future__ import annotations

import csv
import json

import pytest

from online_gpis.experiments.run import make_config, run_episode


def _is_timing(key: str) -> bool:
    """Columns that are timings (or the metric's own) and may differ between runs."""
    return key.endswith("_s") or key.startswith("surface_")


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_surface_in_summary_and_steps_unchanged(tmp_path):
    base = ["mppi.samples=100", "max_steps=25", "figure=false"]
    runs = {
        "off": base + ["surface.enabled=false"],
        "end": base,
        "every": base + ["surface.every_k=5"],
    }
    rows = {}
    for name, over in runs.items():
        run_episode(make_config("point", "gpis", 3, over), tmp_path / name, progress=False)
        rows[name] = _rows(tmp_path / name / "steps.csv")
    s_off = json.loads((tmp_path / "off" / "summary.json").read_text())
    s_end = json.loads((tmp_path / "end" / "summary.json").read_text())
    assert "surface" not in s_off
    surf = s_end["surface"]
    assert surf["region"] == "L" and surf["grid"]["shape"][2] == 1  # the point's plane
    assert surf["L"]["cells"] >= 0 and surf["surface_samples"] > 0
    assert 0.0 <= surf["L"]["recall"] <= 1.0
    # identical non-timing columns with the metric off, at the end and every 5 steps
    keys = [k for k in rows["off"][0] if not _is_timing(k)]
    assert set(rows["end"][0]) == set(rows["off"][0])
    for name in ("end", "every"):
        assert [[r[k] for k in keys] for r in rows[name]] == [[r[k] for k in keys] for r in rows["off"]]
    every = rows["every"]
    assert every[4]["surface_L_recall"] != "" and every[3]["surface_L_recall"] == ""


def test_surface_settings_are_checked():
    with pytest.raises(ValueError, match="surface.d_m"):
        make_config("point", "gpis", 0, ["surface.d_m=-1"])
    with pytest.raises(ValueError, match="record"):
        make_config("point", "gpis", 0, ["record=vhs"])


def test_table_surface_prints_median_and_iqr_per_row(tmp_path, capsys):
    from online_gpis.cli import main

    res = tmp_path / "res"
    for seed in (0, 1):
        cfg = make_config("point", "gpis", seed, ["mppi.samples=100", "max_steps=15", "figure=false"])
        run_episode(cfg, res / "point" / "gpis" / f"seed-{seed:03d}", progress=False)
    assert main(["table", str(res), "--surface"]) == 0
    out = capsys.readouterr().out
    # labelled like Table I's row for these trials: their settings off the defaults in brackets
    row = next(line for line in out.splitlines()
               if line.startswith("| point | gpis [max_steps=15, mppi.samples=100] | 2 | L |"))
    assert row.count("[") >= 5 and (res / "surface.md").is_file()  # recall unseen: "-" (one wall, touched)


@pytest.mark.sim
def test_peg_truth_is_the_walls_in_the_plane_of_motion():
    import numpy as np

    from online_gpis.experiments.run import bind_task
    from online_gpis.experiments.surface import task_truth

    cfg = make_config("peg-t", "gpis", 0)
    binding = bind_task(cfg)
    try:
        obs, _ = binding.env.reset(seed=0)
        # the peg pressed against the stem's right face (x 0.015 + the peg's half-width 0.015)
        at_stem = np.array(obs, dtype=np.float64)
        at_stem[:2] = (0.031, 0.07)
        states = np.stack([np.asarray(obs, dtype=np.float64), at_stem])
        truth = task_truth("peg-t", binding, states, np.array([True]))
    finally:
        binding.env.close()
    assert truth.names == ("top bar", "stem") and truth.clearance_m == pytest.approx(0.015)
    assert truth.lo[2] == truth.hi[2] == pytest.approx(obs[2])  # one layer at the peg's height
    assert np.allclose(truth.surface[:, 2], obs[2])
    stem = truth.surface[np.abs(truth.surface[:, 1] - 0.07) < 0.05]
    assert truth.seen[np.abs(truth.surface[:, 1] - 0.07) < 0.05].all() and len(stem) > 0
    assert not truth.seen[truth.surface[:, 1] > 0.2].any()  # the top bar's far face: never touched
