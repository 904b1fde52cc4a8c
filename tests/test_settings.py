"""The (task, method) settings table (``online_gpis.settings``)."""

import pytest

from online_gpis.config import ConfigError
from online_gpis.experiments.run import make_config
from online_gpis.methods import METHODS
from online_gpis.settings import SETTINGS, TaskDefaults, task_defaults
from online_gpis.tasks.registry import runnable_tasks


def test_every_runnable_task_has_settings_and_only_those():
    assert set(SETTINGS) == set(runnable_tasks())


def test_each_pair_gives_defaults_or_a_clear_refusal():
    ran = 0
    for task in SETTINGS:
        for method in METHODS:
            try:
                d = task_defaults(task, method)
            except ConfigError as e:
                assert method in str(e) and ("camera" in str(e) or "no rope implementation" in str(e))
                continue
            assert isinstance(d, TaskDefaults) and d.max_steps > 0
            ran += 1
    assert ran == 25  # the pairs of tests/experiments/test_registry.py's contract test


def test_the_table_is_what_a_run_starts_from():
    d = task_defaults("rope", "partial-sdf")
    assert (d.mppi.samples, d.mppi.horizon, d.mppi.rollout_autocast) == (3000, 150, "bfloat16")
    assert task_defaults("rope", "gpis").mppi.samples == 300
    assert [task_defaults(t, "gpis").mppi.horizon for t in ("peg-t", "peg-u", "peg-i")] == [10, 15, 20]
    assert task_defaults("peg-random", "gpis").mppi.horizon == 20  # Peg-I's column
    assert task_defaults("peg-random", "gpis").env == {"layout_seed": None}
    assert task_defaults("peg-u", "tampc").tampc.speed_window == 15
    cfg = make_config("peg-u", "tampc", 0)
    assert cfg.tampc == task_defaults("peg-u", "tampc").tampc and cfg.mppi.horizon == 15


def test_unknown_task_names_the_table():
    with pytest.raises(ConfigError, match="online_gpis.settings.SETTINGS"):
        task_defaults("peg-z", "gpis")
