"""The state-estimator registry: name -> ``"module:function"`` factory, ``factory(cfg, binding)``.

>>> est = make_estimator("cdcpd", cfg, binding)    # cfg: a RunConfig, binding: a TaskBinding

Factories are imported only when an estimator is made. The estimators import their base class
from :mod:`online_gpis.tracking.base`, never this registry, so the two do not import each other.
"""

from __future__ import annotations

import importlib

from online_gpis.tracking.base import StateEstimator

ESTIMATORS: dict[str, str] = {
    "true": "online_gpis.tracking.base:make_true_state",
    "cdcpd": "online_gpis.tracking.rope_estimator:make_cdcpd_estimator",
}


#: the tasks an estimator can run on, for those that cannot run on every task (the rope tracker
#: needs a rope and a camera); an estimator not listed here runs on any task
ESTIMATOR_TASKS: dict[str, tuple[str, ...]] = {"cdcpd": ("rope",)}


def estimator_runs_on(name: str, task: str) -> bool:
    """Whether estimator ``name`` can feed task ``task`` (:data:`ESTIMATOR_TASKS`)."""
    return task in ESTIMATOR_TASKS.get(name, (task,))


def make_estimator(name: str, cfg: object, binding: object) -> StateEstimator:
    """Build the estimator ``name`` for a run config and a bound task."""
    if name not in ESTIMATORS:
        raise ValueError(f"unknown state estimator {name!r}; known: {list(ESTIMATORS)}")
    module, fn = ESTIMATORS[name].split(":")
    return getattr(importlib.import_module(module), fn)(cfg, binding)
