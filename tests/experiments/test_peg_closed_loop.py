"""Closed loop on a real peg task (PyBullet + shipped MLP): the paper's method reaches the hole."""

import pytest

from online_gpis.experiments.run import make_config, run_episode


@pytest.mark.sim
@pytest.mark.slow
def test_gpis_solves_peg_t(tmp_path):
    cfg = make_config("peg-t", "gpis", 0, ["max_steps=120", "figure=false"])
    s = run_episode(cfg, tmp_path, progress=False)
    assert s["success"], f"peg-t not solved in {s['steps']} steps (final distance {s['final_distance']})"
    assert s["contacts"] > 0  # it met the stem it was never told about
    assert s["gpis_size"] == 1 + 2 * s["steps"]  # goal seed + visited and predicted point per step


@pytest.mark.sim
def test_nominal_mppi_does_not_solve_peg_t(tmp_path):
    cfg = make_config("peg-t", "mppi", 0, ["max_steps=40", "figure=false"])
    s = run_episode(cfg, tmp_path, progress=False)
    assert not s["success"] and s["contacts"] > 10
