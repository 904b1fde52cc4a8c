"""The method registry: name -> controller factory + the cost switches that define the method.

>>> METHODS["gpis-no-uncertainty"].cost_switches
{'use_uncertainty': False, 'use_gpis': True}
>>> ctrl = METHODS["gpis"].make(cfg, binding)      # cfg: a RunConfig, binding: a TaskBinding

Factories are string entry points (``"module:function"``, called as ``factory(cfg, binding)``),
imported only when a controller is made. The registry sits above the controllers and the
baselines it names (``control/``, ``baselines/``), beside the task registry, and below the
experiments that use both (``tests/test_layering.py`` checks this, entry points included).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from online_gpis.control.base import Controller
    from online_gpis.control.settings import ControlBinding, ControlSettings


@dataclass(frozen=True)
class MethodSpec:
    """One registered method.

    Attributes:
        name: method name (``gpis``).
        entry_point: ``"module:function"``, ``factory(cfg, binding) -> Controller``.
        cost_switches: :class:`~online_gpis.control.gpis_mppi.CostConfig` fields this method
            fixes (applied over the task's cost defaults).
        description: one line for listings.
    """

    name: str
    entry_point: str
    cost_switches: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    def __post_init__(self) -> None:
        if ":" not in self.entry_point:
            raise ValueError(f"method {self.name!r}: entry_point must be 'module:function'")

    def make(self, cfg: ControlSettings, binding: ControlBinding) -> Controller:
        """Import the factory and build the controller."""
        module, name = self.entry_point.split(":")
        return getattr(importlib.import_module(module), name)(cfg, binding)


_GPIS = "online_gpis.control.gpis_mppi:make_gpis_mppi"

METHODS: dict[str, MethodSpec] = {
    "gpis": MethodSpec(
        "gpis", _GPIS, {"use_uncertainty": True, "use_gpis": True},
        "the paper's method: J_g + alpha J_o + J_c + beta J_e with upper bounds mu + Z sigma",
    ),
    "gpis-no-uncertainty": MethodSpec(
        "gpis-no-uncertainty", _GPIS, {"use_uncertainty": False, "use_gpis": True},
        "the ablation: no J_e, the posterior mean instead of the upper bound",
    ),
    "mppi": MethodSpec(
        "mppi", _GPIS, {"use_uncertainty": False, "use_gpis": False},
        "nominal MPPI on the goal cost only (no GPIS)",
    ),
    "tampc": MethodSpec(
        "tampc", "online_gpis.baselines.tampc:make_tampc",
        {"use_uncertainty": False, "use_gpis": False}, "the TAMPC baseline (Zhong et al.)",
    ),
    "partial-sdf": MethodSpec(
        "partial-sdf", "online_gpis.baselines.partial_sdf:make_partial_sdf",
        {"use_uncertainty": False, "use_gpis": False},
        "MPPI with a fixed SDF of the camera's partial view (tasks with a camera)",
    ),
}


def method_spec(name: str) -> MethodSpec:
    """The spec of ``name``; unknown names list the known ones."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; known: {list(METHODS)}")
    return METHODS[name]
