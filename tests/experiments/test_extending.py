"""docs/extending.md, checked: a method and a state estimator added from outside the package.

Each takes two files, as the guide says: a module with the factory (written to a temporary folder
here) and the one line that registers it (here: the test's own registration).
"""

from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

from online_gpis.experiments.run import make_config, run_episode
from online_gpis.methods import METHODS, MethodSpec
from online_gpis.tracking.registry import ESTIMATORS

TOY_METHOD = '''
import torch
from online_gpis.control.base import Controller

class StraightLine(Controller):
    """Step straight at the goal, at most one unit control per step."""

    def __init__(self, binding):
        super().__init__()
        self.nx, self.nu = binding.nx, binding.nu
        self.goal = binding.goals()[0][: binding.nu]  # goals are 3-d component positions

    def reset(self, state):
        pass

    def observe(self, state, action, next_state, frame=None):
        self.diagnostics = {"toy_moved": float((next_state - state).norm())}

    def command(self, state):
        d = self.goal.to(state) - state[: self.nu]
        return d / max(1.0, float(d.abs().max()))

def make(cfg, binding):
    return StraightLine(binding)
'''

TOY_ESTIMATOR = '''
import numpy as np
from online_gpis.tracking.base import StateEstimator

class Offset(StateEstimator):
    """The true state shifted by a constant: a stand-in for a biased sensor."""

    name = "toy-offset"

    reads_true_state = True  # a stand-in: a real sensor model reads only ``sensors``

    def reset(self, x0, sensors):
        return self.update(sensors, truth=x0)

    def update(self, sensors, truth=None):
        self.diagnostics = {"offset": 1e-3}
        return np.asarray(truth, dtype=np.float64) + 1e-3

def make(cfg, binding):
    return Offset()
'''


@pytest.fixture
def toy_modules(tmp_path, monkeypatch):
    for name, text in (("toy_method", TOY_METHOD), ("toy_estimator", TOY_ESTIMATOR)):
        (tmp_path / f"{name}.py").write_text(textwrap.dedent(text))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(METHODS, "toy", MethodSpec("toy", "toy_method:make", description="a toy"))
    monkeypatch.setitem(ESTIMATORS, "toy-offset", "toy_estimator:make")
    yield
    for name in ("toy_method", "toy_estimator"):
        sys.modules.pop(name, None)


def test_a_registered_toy_method_and_estimator_run_an_episode(toy_modules, tmp_path):
    cfg = make_config("point", "toy", 0, ["estimator=toy-offset", "max_steps=4", "figure=false"])
    summary = run_episode(cfg, tmp_path / "run", progress=False)
    assert summary["method"] == "toy" and summary["estimator"] == "toy-offset" and summary["steps"] >= 1
    import csv

    rows = list(csv.DictReader((tmp_path / "run" / "steps.csv").open()))
    assert "toy_moved" in rows[0] and "est_offset" in rows[0]
    x = np.array([float(rows[0]["x0"]), float(rows[0]["x1"])])
    xe = np.array([float(rows[0]["xe0"]), float(rows[0]["xe1"])])
    np.testing.assert_allclose(xe - x, 1e-3)  # the controller saw the toy estimate


def test_an_unregistered_method_is_named():
    from online_gpis.config import ConfigError

    with pytest.raises(ConfigError, match="unknown method 'toy'"):
        make_config("point", "toy", 0)
