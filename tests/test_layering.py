"""The library core (gpis/, control/) imports no task, experiment or simulator code."""

import subprocess
import sys

import pytest


def test_core_does_not_import_tasks_or_simulators():
    code = (
        "import sys; import online_gpis.gpis.model, online_gpis.gpis.labels, online_gpis.gpis.prior, "
        "online_gpis.control.gpis_mppi, online_gpis.control.costs; "
        "bad = [m for m in sys.modules if m.startswith(('online_gpis.tasks', 'online_gpis.experiments',"
        " 'online_gpis.baselines', 'pybullet', 'mujoco', 'dm_control'))]; print(bad); assert not bad"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow  # six interpreter starts: 16 s measured
def test_cli_help_for_every_command():
    for cmd in ([], ["run"], ["sweep"], ["table"], ["figures"], ["config"]):
        r = subprocess.run(
            [sys.executable, "-m", "online_gpis.cli", *cmd, "--help"], capture_output=True, text=True
        )
        assert r.returncode == 0 and "usage" in r.stdout, r.stderr


def test_resolving_a_config_imports_no_simulator():
    code = (
        "import sys\n"
        "from online_gpis.experiments.run import make_config\n"
        "for t in ('peg-u', 'peg-random', 'rope', 'point'):\n"
        "    make_config(t, 'gpis', 0)\n"
        "bad = [m for m in ('pybullet', 'mujoco') if m in sys.modules]\n"
        "assert not bad, bad\n"
        "from online_gpis.tasks.peg import PegEnv, NX\n"  # the env itself still loads on use
        "assert 'pybullet' in sys.modules and NX == 5, NX\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
