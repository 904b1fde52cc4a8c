"""The library core (gpis/, control/) imports no task, experiment or simulator code, and the whole
import graph has no circle and no import against the layering (below)."""

import ast
import re
import subprocess
import sys
from pathlib import Path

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


# ----------------------------------------------------------------------------- the import graph
# The import graph of ``online_gpis``: no circle, and no import against the layering.
#
# Every ``import``, ``from ... import`` (at any depth: lazy imports inside functions count) and
# ``"module:function"`` entry-point string in ``src/online_gpis`` is an edge. Packages are layered,
# lowest first; a module may import its own package and any lower layer, never a higher one:
#
# ====== =========================================================================
# layer  packages
# ====== =========================================================================
# 0      ``config``, ``native``, ``perception``, ``sim_checks``
# 1      ``gpis``, ``dynamics``, ``tracking``, ``viz``
# 2      ``control``
# 3      ``baselines``
# 4      ``methods`` (the method registry), ``settings`` (the (task, method) table), ``tasks``
# 5      ``experiments``, ``envs``
# 6      ``cli``
# ====== =========================================================================
#
# The root package's ``__init__`` is the front door (``online_gpis.register_envs`` imports the
# Gymnasium ids lazily): it may name any layer. ``from online_gpis import native`` is an edge to
# ``online_gpis.native``.



SRC = Path(__file__).resolve().parents[1] / "src"
LAYERS = {
    "": 7, "config": 0, "native": 0, "perception": 0, "sim_checks": 0,
    "gpis": 1, "dynamics": 1, "tracking": 1, "viz": 1,
    "control": 2,
    "baselines": 3,
    "methods": 4, "settings": 4, "tasks": 4,
    "experiments": 5, "envs": 5,
    "cli": 6,
}
_ENTRY = re.compile(r"\b(online_gpis(?:\.\w+)+):\w+")


def _is_module(name: str) -> bool:
    base = SRC.joinpath(*name.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def edges() -> dict[str, set[str]]:
    """module -> the online_gpis modules it imports or names as an entry point."""
    out: dict[str, set[str]] = {}
    for path in sorted((SRC / "online_gpis").rglob("*.py")):
        mod = module_name(path)
        deps = out.setdefault(mod, set())
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                if node.module.startswith("online_gpis"):
                    subs = [f"{node.module}.{a.name}" for a in node.names]
                    found = [m for m in subs if _is_module(m)]
                    deps.update(found or [node.module])
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name.startswith("online_gpis"))
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                deps.update(_ENTRY.findall(node.value))
        deps.discard(mod)
    return out


def package(mod: str) -> str:
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_every_package_has_a_layer():
    missing = sorted({package(m) for m in edges()} - set(LAYERS))
    assert not missing, f"give these packages a layer in LAYERS: {missing}"


def test_no_import_against_the_layering():
    bad = [
        f"{a} -> {b}" for a, deps in edges().items() for b in sorted(deps)
        if package(a) != package(b) and LAYERS[package(b)] > LAYERS[package(a)]
    ]
    assert all(package(a) != "" or a == "online_gpis" for a in edges())  # only the front door
    assert not bad, "imports against the layering:\n" + "\n".join(bad)


def test_task_rooms_hold_task_facts_not_method_settings():
    """The rooms import no controller, baseline, method registry or settings table: what a method
    runs with on a task is ``online_gpis.settings``'s (the GPIS's surface metric, a task fact the
    rooms give through ``true_obstacles``, is the one library import they may make)."""
    bad = [
        f"{a} -> {b}" for a, deps in edges().items() if package(a) == "tasks" for b in sorted(deps)
        if package(b) in ("control", "baselines", "methods", "settings")
    ]
    assert not bad, "task rooms naming method settings:\n" + "\n".join(bad)


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (found := visit(m)):
                return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)):
            return found
    return None


def test_no_circle_between_modules():
    graph = edges()
    # a package's __init__ re-exporting its own modules is not a circle between modules
    graph = {a: {b for b in deps if not (a == b.rsplit(".", 1)[0] or b == a.rsplit(".", 1)[0])}
             for a, deps in graph.items()}
    circle = _cycle(graph)
    assert circle is None, " -> ".join(circle)


def test_the_checks_see_lazy_imports_and_entry_points():
    e = edges()
    assert "online_gpis.baselines.tampc" in e["online_gpis.methods"]  # an entry-point string
    assert "online_gpis.tasks.registry" in e["online_gpis.tasks.peg.data"]  # a lazy import
    assert "online_gpis.native" in e["online_gpis.control.costs"]  # from online_gpis import native
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
