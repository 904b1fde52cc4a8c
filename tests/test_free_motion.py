"""scripts/free_motion.py and robustness_table.motion_ratios on synthetic peg runs."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

_ROOT = Path(__file__).resolve().parents[1]


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


fm = _load("free_motion", _ROOT / "scripts" / "free_motion.py")
# the synthetic peg runs and stand-in model of the robustness table's tests
helpers = _load("robustness_table_tests", _ROOT / "tests" / "test_robustness_table.py")


def test_ratio_is_observed_over_predicted_on_free_transitions() -> None:
    rows = helpers._steps(0.6, [0, 0, 0, 1, 0, 0], [1.0] * 6)
    r = fm.robustness_table.motion_ratios(rows, helpers._nominal, 1)
    # free transitions 1->2, 2->3, 5->6; the world moves 0.6 of what the model predicts
    np.testing.assert_allclose(r, [0.6, 0.6, 0.6])
    still = [dict(row, u0="0.0", u1="0.0") for row in helpers._steps(1.0, [0] * 4, [1.0] * 4)]
    assert fm.robustness_table.motion_ratios(still, helpers._nominal, 1).size == 0  # 0/0: left out


def test_the_share_at_or_below_half_splits_by_the_drive_force_cap(tmp_path: Path) -> None:
    rows = helpers._steps(1.0, [0] * 5, [1.0] * 5)
    for r, f in zip(rows, [0.0, 10.0, 3.0, 10.2, 1.0], strict=True):
        r["x4"] = repr(-f)
    idx = np.arange(4)  # transitions 1->2 ... 4->5 end at rows 1..4
    assert fm._at_cap(rows, "peg-t", idx).tolist() == [True, False, True, False]
    assert fm._at_cap(rows, "rope", idx) is None
    trials = [(np.array([0.2, 1.0, 0.4, 1.0]), np.array([True, False, True, False])),
              (np.array([0.3, 0.9]), np.array([True, True]))]
    s = fm.summarise(trials)
    assert s["at_cap"] == 4 and s["le_half_at_cap"] == pytest.approx(0.75)
    assert s["le_half_below_cap"] == 0.0
    assert fm._split(s) == "75.0 % of 4 / 0.0 % of 2"
    assert "at_cap" not in fm.summarise([(np.ones(3), None)]) and fm._split({"n": 3}) == "-"


def test_summary_quantiles_shares_and_gamma() -> None:
    s = fm.summarise([np.array([0.05, 0.5, 1.0]), np.array([1.0, 1.0])])
    assert s["trials"] == 2 and s["n"] == 5
    assert s["q50"] == pytest.approx(1.0)
    assert s["le_half"] == pytest.approx(0.4) and s["le_tenth"] == pytest.approx(0.2)
    assert s["gamma_q05"] == pytest.approx(0.5 / np.percentile([0.05, 0.5, 1.0, 1.0, 1.0], 5))
    assert fm.summarise([np.ones(4)])["gamma_q05"] == 1.0  # never below the paper's gamma
    assert fm.summarise([]) == {"trials": 0, "n": 0}


def test_folders_group_by_condition_and_method(tmp_path: Path) -> None:
    for seed in (0, 1):
        helpers._run_folder(tmp_path / "nominal", seed, 1.0, [])
        helpers._run_folder(tmp_path / "slow", seed, 0.4, ["env.command_gain=0.4"])
    groups = fm.ratios_by_condition([tmp_path / "nominal", tmp_path / "slow"],
                                    models={"peg-t": helpers._nominal})
    assert set(groups) == {("peg-t", "nominal", "gpis"), ("peg-t", "env.command_gain=0.4", "gpis")}
    slow = fm.summarise(groups[("peg-t", "env.command_gain=0.4", "gpis")])
    assert slow["n"] == 6 and slow["q50"] == pytest.approx(0.4) and slow["le_half"] == 1.0
    text = fm.markdown(groups)
    assert text.index("| nominal |") < text.index("env.command_gain=0.4")
    with pytest.raises(ValueError, match="no trial of method.s. tampc; the sources hold gpis"):
        fm.ratios_by_condition([tmp_path / "nominal"], methods=["tampc"], models={"peg-t": helpers._nominal})
    with pytest.raises(ValueError, match="comes from"):  # the same trial twice
        fm.ratios_by_condition([tmp_path / "nominal"] * 2, models={"peg-t": helpers._nominal})
    one = fm.ratios_by_condition([tmp_path / "nominal"], models={"peg-t": helpers._nominal},
                                 seeds=range(1, 2))
    assert len(one[("peg-t", "nominal", "gpis")]) == 1
    with pytest.raises(ValueError, match="not a results folder"):
        fm.ratios_by_condition([tmp_path / "nominal" / "missing.csv"])
