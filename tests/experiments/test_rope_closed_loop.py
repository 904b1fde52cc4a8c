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

