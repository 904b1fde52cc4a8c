"""scripts/label_counts.py counts the visual labels of finished trials from their steps.csv."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import pytest

from online_gpis.experiments.sweep import make_trials, run_sweep

_SPEC = importlib.util.spec_from_file_location(
    "label_counts", Path(__file__).resolve().parents[1] / "scripts" / "label_counts.py"
)
label_counts = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(label_counts)


@pytest.mark.sim
def test_counts_come_from_the_trials_steps(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "res"
    trials = make_trials(["rope"], ["gpis"], 2, overrides=("max_steps=3", "figure=false", "estimator=true"))
    run_sweep(trials, out, progress=False)
    # the truth, read here by hand from every trial's steps.csv
    steps = contact = visible = 0
    for d in sorted(out.glob("rope/gpis/seed-*")):
        rows = list(csv.DictReader((d / "steps.csv").open()))
        steps += len(rows)
        contact += sum(float(r["n_contact"]) for r in rows)
        visible += sum(float(r["n_visible"]) for r in rows)
    s = label_counts.label_counts(out)
    assert s["trials"] == 2 and s["steps"] == steps == 6
    assert s["contact_per_episode"] == pytest.approx(contact / 2)
    assert s["visible_per_step"] == pytest.approx(visible / steps) and visible > 0
    assert 0.0 <= s["free_steps_labelled_obstacle"] <= 1.0 and s["final_obstacles_median"] >= 0
    assert s["link_error_m"] == 0.0  # the simulator's state: the estimate is the truth
    assert label_counts.label_counts(out, seeds=1)["trials"] == 1
    assert label_counts.main([str(out)]) == 0 and "2 trials, 6 steps" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="no finished trials"):
        label_counts.label_counts(out, seeds=0)


def test_a_run_without_visual_labels_is_named(tmp_path: Path) -> None:
    out = tmp_path / "res"
    run_sweep(make_trials(["point"], ["gpis"], 1, overrides=("max_steps=2", "figure=false")), out,
              progress=False)
    with pytest.raises(SystemExit, match="no n_visible column"):
        label_counts.label_counts(out)
