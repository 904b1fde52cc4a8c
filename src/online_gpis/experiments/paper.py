"""Table I of the paper as data: success rates and control steps given success.

The paper reports, per environment and method, the success rate over 30 trials and the mean
number of control steps of the successful trials with a 95% confidence half-width
(``95.4 ± 16.9``). A ``-`` in the paper (no successful trial) is ``None`` here.

>>> paper_result("peg-u", "gpis").steps_mean
95.4
"""

from __future__ import annotations

from dataclasses import dataclass

#: Task ids in the order of Table I.
TASKS: tuple[str, ...] = ("peg-u", "peg-i", "peg-t", "rope")
#: Method ids in the order used for our tables and figures.
METHODS: tuple[str, ...] = ("gpis", "tampc", "gpis-no-uncertainty", "partial-sdf")
#: Trials per (task, method) in the paper (Sec. IV: "We evaluate for 30 trials").
PAPER_TRIALS: int = 30

TASK_NAMES: dict[str, str] = {
    "peg-u": "Peg-U",
    "peg-i": "Peg-I",
    "peg-t": "Peg-T",
    "rope": "Sim. Rope Manipulation",
}
METHOD_NAMES: dict[str, str] = {
    "gpis": "Ours (GPIS)",
    "tampc": "TAMPC",
    "gpis-no-uncertainty": "Unc. Ablation",
    "partial-sdf": "Partial SDF",
}


@dataclass(frozen=True)
class PaperResult:
    """One row of Table I.

    Args:
        task: task id (``peg-u``, ``peg-i``, ``peg-t``, ``rope``).
        method: method id (``gpis``, ``tampc``, ``gpis-no-uncertainty``, ``partial-sdf``).
        success: success rate in [0, 1] as printed.
        steps_mean: mean control steps of successful trials; ``None`` for ``-``.
        steps_ci: 95% confidence half-width of the steps; ``None`` for ``-``.
    """

    task: str
    method: str
    success: float
    steps_mean: float | None
    steps_ci: float | None

    @property
    def n_success(self) -> int:
        """Successes out of :data:`PAPER_TRIALS` implied by the printed rate (rounded)."""
        return round(self.success * PAPER_TRIALS)


TABLE1: tuple[PaperResult, ...] = (
    PaperResult("peg-u", "gpis", 0.93, 95.4, 16.9),
    PaperResult("peg-u", "tampc", 0.80, 232.7, 48.0),
    PaperResult("peg-u", "gpis-no-uncertainty", 0.5, 158.1, 67.3),
    PaperResult("peg-i", "gpis", 0.97, 150.1, 18.3),
    PaperResult("peg-i", "tampc", 0.67, 215.7, 23.3),
    PaperResult("peg-i", "gpis-no-uncertainty", 0.0, None, None),
    PaperResult("peg-t", "gpis", 0.97, 83.3, 21.2),
    PaperResult("peg-t", "tampc", 0.80, 152.9, 28.4),
    PaperResult("peg-t", "gpis-no-uncertainty", 0.1, 452.7, 10.8),
    PaperResult("rope", "gpis", 1.0, 128.4, 18.9),
    PaperResult("rope", "gpis-no-uncertainty", 0.87, 264.9, 44.6),
    PaperResult("rope", "tampc", 0.5, 345.5, 38.4),
    PaperResult("rope", "partial-sdf", 0.0, None, None),
)

_BY_KEY: dict[tuple[str, str], PaperResult] = {(r.task, r.method): r for r in TABLE1}


def paper_result(task: str, method: str) -> PaperResult | None:
    """The paper's Table I entry for ``(task, method)``, or ``None`` if the paper has none."""
    return _BY_KEY.get((task, method))


def order_key(task: str, method: str) -> tuple[int, str, int, str]:
    """Sort key: paper tasks and methods first, in paper order, then others alphabetically."""
    ti = TASKS.index(task) if task in TASKS else len(TASKS)
    mi = METHODS.index(method) if method in METHODS else len(METHODS)
    return (ti, task, mi, method)
