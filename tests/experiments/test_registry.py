"""The task and method registries: one list of tasks, and a contract every (task, method) meets."""

import csv
import json

import numpy as np
import pytest

from online_gpis.config import ConfigError
from online_gpis.experiments.run import make_config, run_episode
from online_gpis.methods import METHODS, method_spec
from online_gpis.perception import Sensors
from online_gpis.tasks.registry import TASKS, runnable_tasks, task_room
from online_gpis.tracking import ESTIMATORS, TrueState, make_estimator


def test_one_list_of_tasks_and_methods():
    assert set(runnable_tasks()) == {"peg-u", "peg-i", "peg-t", "peg-random", "rope", "point"}
    assert "peg-empty" in TASKS and "peg-empty" not in runnable_tasks()
    assert set(METHODS) >= {"gpis", "gpis-no-uncertainty", "mppi", "tampc"}
    with pytest.raises(ValueError, match="known tasks"):
        task_room("nope")
    with pytest.raises(ValueError, match="known"):
        method_spec("nope")
    with pytest.raises(ValueError, match="known"):
        make_estimator("nope", None, None)
    assert "true" in ESTIMATORS


def test_the_peg_room_builds_the_registrys_boards():
    """The peg room makes its env without the registry (which names the rooms): same boards."""
    from online_gpis.tasks.peg.room import LAYOUTS

    for task, layout in LAYOUTS.items():
        assert TASKS[task].kwargs == {"layout": layout}
        assert TASKS[task].room == "online_gpis.tasks.peg.room"


def test_cli_lists_come_from_the_registry(capsys):
    """``run --task`` and ``config --task`` take exactly the runnable tasks of the registry."""
    from online_gpis.cli import build_parser

    p = build_parser()
    for command in ("run", "config"):
        for task in runnable_tasks():
            assert p.parse_args([command, "--task", task]).task == task
        for task in set(TASKS) - set(runnable_tasks()):
            with pytest.raises(SystemExit):
                p.parse_args([command, "--task", task])
            err = capsys.readouterr().err
            assert "invalid choice" in err and all(t in err for t in runnable_tasks())


def test_method_switches_come_from_the_method_registry():
    for m, spec in METHODS.items():
        cfg = make_config("rope" if m == "partial-sdf" else "point", m)  # partial-sdf needs a camera
        for k, v in spec.cost_switches.items():
            assert getattr(cfg.cost, k) == v, (m, k)


def test_layout_only_where_a_task_takes_layouts():
    with pytest.raises(ConfigError, match="takes no layout"):
        make_config("point", "gpis", 0, ["layout=x.yaml"])


def test_voxel_prior_needs_a_camera(tmp_path):
    cfg = make_config("point", "gpis", 0, ["gpis.prior=voxel", "max_steps=2", "figure=false"])
    with pytest.raises(ValueError, match="has no camera"):
        run_episode(cfg, None, progress=False)


def test_true_state_estimator_passes_the_state_through():
    est = TrueState()
    obs = np.arange(5.0)
    assert np.array_equal(est.reset(obs, Sensors()), obs)
    out = est.update(Sensors(), truth=obs)
    out[0] = 99.0
    assert obs[0] == 0.0  # a copy, not a view
    assert est.reads_true_state
    with pytest.raises(ValueError, match="needs the simulator's state"):
        est.update(Sensors())


@pytest.mark.parametrize("method", ["gpis", "gpis-no-uncertainty", "mppi", "tampc"])
def test_contract_point_every_method(tmp_path, method):
    """Seeded determinism, finite states, action bounds, a complete run folder."""
    over = ["mppi.samples=64", "max_steps=6"]
    cfg = make_config("point", method, 1, over)
    a = run_episode(cfg, tmp_path / "a", progress=False)
    b = run_episode(cfg, tmp_path / "b", progress=False)
    assert a["steps"] == b["steps"]
    files = {p.name for p in (tmp_path / "a").iterdir()}
    assert {"config.json", "steps.csv", "summary.json", "figure.png"} <= files
    rows = list(csv.DictReader(open(tmp_path / "a" / "steps.csv")))
    rows_b = list(csv.DictReader(open(tmp_path / "b" / "steps.csv")))
    x = np.array([[float(r[f"x{i}"]) for i in range(3)] for r in rows])
    xe = np.array([[float(r[f"xe{i}"]) for i in range(3)] for r in rows])
    u = np.array([[float(r[f"u{i}"]) for i in range(2)] for r in rows])
    assert np.isfinite(x).all() and np.array_equal(x, xe)  # the true-state estimator
    assert (np.abs(u) <= 1.0 + 1e-9).all()
    assert [r["x0"] for r in rows] == [r["x0"] for r in rows_b]
    conf = json.loads((tmp_path / "a" / "config.json").read_text())["config"]
    assert conf["estimator"] == "true" and conf["method"] == method


def _pairs() -> list[tuple[str, str]]:
    """Every runnable task with every method it takes (a room refuses a method it has none of)."""
    out = []
    for task in runnable_tasks():
        for method in METHODS:
            try:
                make_config(task, method, 0)
            except ConfigError:
                continue
            out.append((task, method))
    return out


#: cheap settings for the contract (the same on both runs; the rope's partial SDF keeps its
#: K x T small so that three plans take seconds)
_CHEAP = {"mppi.samples": 32, "max_steps": 3, "figure": "false"}
_SIM = {"peg-u", "peg-i", "peg-t", "peg-random", "rope"}


def _non_timing(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if not k.endswith("_s")} for r in rows]


@pytest.mark.slow
@pytest.mark.parametrize(("task", "method"), [
    pytest.param(t, m, marks=[pytest.mark.sim] if t in _SIM else []) for t, m in _pairs()
])
def test_contract_every_task_and_method(tmp_path, task, method):
    """Every registered (task, method): three steps twice from one seed give the same steps.csv
    in every column but the timings (states, estimates, actions, costs, labels), the actions
    stay within the controller's bounds, and the run folder is complete."""
    over = [f"{k}={v}" for k, v in _CHEAP.items()]
    if method == "partial-sdf":
        over.append("mppi.horizon=10")
    cfg = make_config(task, method, 2, over)
    a = run_episode(cfg, tmp_path / "a", progress=False)
    b = run_episode(cfg, tmp_path / "b", progress=False)
    assert a["steps"] == b["steps"] >= 1 and a["success"] == b["success"]
    rows = list(csv.DictReader(open(tmp_path / "a" / "steps.csv")))
    rows_b = list(csv.DictReader(open(tmp_path / "b" / "steps.csv")))
    assert _non_timing(rows) == _non_timing(rows_b)
    nu = len(cfg.mppi.u_min)
    u = np.array([[float(r[f"u{i}"]) for i in range(nu)] for r in rows])
    assert (u >= np.array(cfg.mppi.u_min) - 1e-9).all() and (u <= np.array(cfg.mppi.u_max) + 1e-9).all()
    files = {p.name for p in (tmp_path / "a").iterdir()}
    assert {"config.json", "steps.csv", "summary.json"} <= files and "status.json" not in files
    conf = json.loads((tmp_path / "a" / "config.json").read_text())["config"]
    assert (conf["task"], conf["method"], conf["seed"]) == (task, method, 2)
