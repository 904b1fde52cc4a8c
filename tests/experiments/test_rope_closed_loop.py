"""A short closed loop on the rope (MuJoCo robot + camera + shipped MLP + GPIS-MPPI)."""

import csv
import json
import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from online_gpis.experiments.run import make_config, run_episode  # noqa: E402
from online_gpis.settings import task_defaults  # noqa: E402

SMALL = ["mppi.samples=48", "mppi.horizon=6", "gpis.d_max=400"]


@pytest.mark.sim
@pytest.mark.slow
def test_rope_gpis_short_loop_learns_from_camera_and_dynamics(tmp_path):
    # the ground-truth state source (the rope's default is the tracker since it follows the paper)
    cfg = make_config("rope", "gpis", 0, [*SMALL, "max_steps=6", "estimator=true"])
    s = run_episode(cfg, tmp_path, progress=False)
    assert s["steps"] == 6 and not s["success"]
    rows = list(csv.DictReader(open(tmp_path / "steps.csv")))
    x = np.array([[float(r[f"x{i}"]) for i in range(81)] for r in rows])
    xe = np.array([[float(r[f"xe{i}"]) for i in range(81)] for r in rows])
    u = np.array([[float(r[f"u{i}"]) for i in range(6)] for r in rows])
    assert np.isfinite(x).all() and np.array_equal(x, xe)  # ground-truth state source
    assert (np.abs(u) <= cfg.mppi.u_max[0] + 1e-9).all()
    # visual labels ran: most links are visible from the camera at the start
    assert all(int(r["n_visible"]) >= 15 for r in rows)
    # the data set: goal seed + 25 visited per step + predictions of the links not seen
    assert s["gpis_size"] > 1 + 25 * 6
    for name in ("figure.png", "gpis.png", "gpis.npz", "config.json", "summary.json"):
        assert (tmp_path / name).is_file(), name
    conf = json.loads((tmp_path / "config.json").read_text())["config"]
    assert conf["gpis"]["prior"] == "voxel" and conf["mppi"]["samples"] == 48


@pytest.mark.sim
def test_rope_rejects_what_it_does_not_run():
    from online_gpis.config import ConfigError

    with pytest.raises(ConfigError, match="no rope implementation"):
        task_defaults("rope", "point-only")
    with pytest.raises(ConfigError, match="takes no layout"):
        make_config("rope", "gpis", 0, ["layout=x.yaml"])
    with pytest.raises(ConfigError, match="env.nope"):
        cfg = make_config("rope", "gpis", 0, ["env.step_limit_m=0.01"])
        assert cfg.env["step_limit_m"] == 0.01
        make_config("rope", "gpis", 0, ["env.nope=1"])


def test_rope_env_options_are_checked_before_a_run():
    from online_gpis.config import ConfigError

    with pytest.raises(ConfigError, match="step_limit_m"):
        make_config("rope", "gpis", 0, ["env.step_limit_m=-1"])


@pytest.mark.sim
@pytest.mark.parametrize("method", ["tampc", "partial-sdf", "mppi", "gpis-no-uncertainty"])
def test_rope_baselines_run(tmp_path, method):
    over = ["mppi.samples=32", "mppi.horizon=4", "max_steps=3", "figure=false", "gpis.d_max=300"]
    s = run_episode(make_config("rope", method, 1, over), tmp_path, progress=False)
    assert s["steps"] == 3 and np.isfinite(s["final_distance"])



@pytest.mark.sim
@pytest.mark.parametrize("mode", ["commanded", "applied"])
def test_observe_action_tells_the_controller_the_command_or_what_the_robot_executed(
    tmp_path, monkeypatch, mode
):
    from online_gpis.control.gpis_mppi import GPISMPPIController as GPISMPPI
    from online_gpis.tasks.rope.env import RopeEnv

    told, applied, commanded = [], [], []
    observe, step = GPISMPPI.observe, RopeEnv.step

    def spy_observe(self, state, action, next_state, frame=None):
        told.append(action.detach().double().cpu().numpy().copy())
        return observe(self, state, action, next_state, frame)

    def spy_step(self, action):
        out = step(self, action)
        commanded.append(np.asarray(action, dtype=np.float64).copy())
        applied.append(out[-1]["u_applied"].copy())
        return out

    monkeypatch.setattr(GPISMPPI, "observe", spy_observe)
    monkeypatch.setattr(RopeEnv, "step", spy_step)
    # a workspace 2 cm deep round the tools' start height: the box cuts the commands' z motion
    box = ["env.workspace_low=[0.3,-0.6,0.69]", "env.workspace_high=[0.9,0.6,0.71]"]
    cfg = make_config("rope", "gpis", 0, [*SMALL, "max_steps=4", "estimator=true",
                                          f"observe_action={mode}", *box])
    run_episode(cfg, tmp_path, progress=False)
    assert len(told) == 4
    rows = list(csv.DictReader(open(tmp_path / "steps.csv")))
    assert ("ua0" in rows[0]) == (mode == "applied")
    expect = applied if mode == "applied" else commanded
    for got, want in zip(told, expect, strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-8)  # the controller's float32
    assert max(np.abs(a - c).max() for a, c in zip(applied, commanded, strict=True)) > 1e-3
