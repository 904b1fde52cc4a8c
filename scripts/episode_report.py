"""One episode read in detail: what happened over time, and the evidence for why it failed.

    python scripts/episode_report.py results/robust_rope_mass2/rope/gpis/seed-003
    python scripts/episode_report.py <run folder> --block 25 --figure report.png --no-model
    python scripts/episode_report.py results/robust_peg_fric2*/peg-i/gpis/seed-* --no-model   # pooled

For issue 24's "what fails and why": a failed episode under a perturbation has three candidate
causes, and each leaves its own trace in the run folder's ``steps.csv``:

* **phantom obstacles**: GPIS updates that held an obstacle label (``min_label`` <= 0: some
  component's label) on steps the simulator reports free of contact (the step and the one
  before; as ``scripts/robustness_table.py`` counts them);
* **tracker loss**: the tracked rope (``xe*`` columns) far from the simulator's (``x*``): the mean
  link error per step, and the tracker's events (fallbacks, empty or failed frames);
* **model error without obstacles**: the nominal model's one-step error on free-space
  transitions of the simulator's state (the shipped MLP or peg model from ``x*`` and the control
  the controller was told of: ``ua*`` in an ``observe_action=applied`` run, else ``u*``;
  ``--no-model`` skips loading it). On the rope, steps where the robot cut the command
  (workspace, IK) count here too: the model predicts the commanded motion.

A GPIS-MPPI episode (``cost_J_*`` columns: each term of J = J_g + alpha J_o + J_c + beta J_e
over the plan's samples, averaged with MPPI's weights) also gets those terms times their weights
from ``config.json``: which term drove the plan (the goal's pull, or the exploration reward
beta J_e far from the goal, where the data set leaves the variance high), with the farthest the
robot went from the goal.

A TAMPC episode (a ``mode`` column) also gets its modes: the steps in each, the first step that
left nominal mode, the recoveries, and the nominal speed ``v_nom`` its stuck test compares with
(0 when it never moved in nominal mode: then the test never fires and it never recovers).

Contact steps in which no component moved more than 0.1 mm from the step before are counted as
*pinned* (held by friction, or pushing into a wall the plan cannot leave), with those on which
the plan's collision term J_c (MPPI-weighted over the samples) is at least the config's ``c``
(to float32 rounding): the samples the plan weights all collide somewhere. On a peg task it
also reads the hand's planar force on the peg (the state's ``x3``, ``x4``), which the
force-limited drive caps near ``PegConfig.max_force_n`` per axis: on free-space steps, how often
an axis is at or above the cap (the drag then takes all the force the drive has), and on
pinned steps, the same.

On the rope it also reads how far the tools fell behind their command (``info_track_error_m``,
steps above :data:`TOOL_LAG_M`): an arm held back by the caught rope, or pressing on the hook
itself. Runs made before ``info_robot_hook_contact`` existed do not record the robot's own hook
contacts; ``scripts/replay_contacts.py`` replays them.

It prints the outcome, the contact history, those three, and the robot's clipping counts, then
a timeline in blocks of ``--block`` steps. Given several run folders, it prints one line per
episode instead, and the totals pooled over them. ``--figure`` draws the distance, contact,
phantom labels, tracker and model error over time (the cost terms are in the text only). It reads the
folder only: nothing is rerun.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from online_gpis.experiments.records import void_reason
from online_gpis.experiments.variants import config_variant

_HERE = Path(__file__).resolve().parent
_SPEC = importlib.util.spec_from_file_location("robustness_table", _HERE / "robustness_table.py")
robustness_table = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(robustness_table)

#: a tracked link farther than this from the simulator's counts as lost (m)
LOST_M = 0.03

#: a contact step in which no component moved farther than this is *pinned* (m)
PINNED_M = 1e-4

#: a rope tool farther than this from its command (``info_track_error_m``) lags it (m): the
#: arm is held back, by the caught rope or by the hook itself
TOOL_LAG_M = 0.05

#: the peg state's planar force of the hand on the peg (``x3``, ``x4``, N): at
#: ``PegConfig.max_force_n`` (the drive's cap per axis; the measured force can exceed it by a
#: little) the drive has no force left, and the hand lags its set point
PEG_FORCE_COLUMNS = ("x3", "x4")

#: the logged cost terms (steps.csv ``cost_<name>``) and the config.json weight of each
COST_TERMS = {"J_g": None, "J_o": "alpha", "J_c": None, "J_e": "beta"}


def cost_weights(config: dict[str, Any]) -> dict[str, float]:
    """Each term's weight in J from a run's ``config.json`` (``config.cost.alpha`` / ``beta``)."""
    cost = config.get("config", config).get("cost", {})
    return {k: 1.0 if w is None else float(cost.get(w, np.nan)) for k, w in COST_TERMS.items()}


def cost_terms(rows: Sequence[dict[str, str]], weights: dict[str, float] | None) -> dict[str, np.ndarray]:
    """The plan's weighted cost terms per step, (T,) each, for the ``cost_*`` columns present."""
    if not rows:
        return {}
    weights = weights or {}
    return {k: weights.get(k, 1.0) * _col(rows, f"cost_{k}") for k in COST_TERMS if f"cost_{k}" in rows[0]}


def _col(rows: Sequence[dict[str, str]], key: str, default: float = np.nan) -> np.ndarray:
    """Column ``key`` as floats (T,); ``default`` where it is missing or empty."""
    return np.array([float(r[key]) if r.get(key) not in (None, "") else default for r in rows])


def _stretches(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs of True in ``mask`` (T,) as (first index, length)."""
    out, start = [], None
    for i, m in enumerate([*mask.tolist(), False]):
        if m and start is None:
            start = i
        elif not m and start is not None:
            out.append((start, i - start))
            start = None
    return out


def _clip_counts(rows: Sequence[dict[str, str]]) -> dict[str, int]:
    """Steps whose command was cut, by what: the workspace box, the IK alone (the env's
    ``ik_clipped`` also holds every workspace cut), the control bound."""
    have = set(rows[0]) if rows else set()
    out = {}
    ws = _col(rows, "info_workspace_clipped", 0.0) > 0
    if "info_workspace_clipped" in have:
        out["workspace"] = int(ws.sum())
    if "info_ik_clipped" in have:
        out["IK alone"] = int(((_col(rows, "info_ik_clipped", 0.0) > 0) & ~ws).sum())
    if "info_u_clipped" in have:
        out["control bound"] = int((_col(rows, "info_u_clipped", 0.0) > 0).sum())
    return out


def tampc_modes(rows: Sequence[dict[str, str]]) -> dict[str, Any] | None:
    """TAMPC's mode history (``mode``, ``n_recoveries``, ``v_nom`` columns), ``None`` for others.

    Returns the steps per mode (``counts``), the first step taken outside nominal mode
    (``first_non_nominal``, ``None`` if none), the recoveries entered (``recoveries``, the last
    row's count), ``v_nom`` at the end (m per step) and ``steps_without_v_nom``: steps taken in
    local mode while ``v_nom`` was 0, when TAMPC's stuck test cannot fire.
    """
    if not rows or "mode" not in rows[0]:
        return None
    from online_gpis.baselines.tampc import MODES  # imported here: only TAMPC folders need it

    modes = [r["mode"] for r in rows]
    v_nom = _col(rows, "v_nom", 0.0)
    t = _col(rows, "t")
    first = next((int(t[i]) for i, m in enumerate(modes) if m != "nominal"), None)
    return {
        "counts": {m: modes.count(m) for m in MODES},
        "first_non_nominal": first,
        "recoveries": int(_col(rows, "n_recoveries", 0.0)[-1]),
        "v_nom": float(v_nom[-1]),
        "steps_without_v_nom": int(sum(m == "local" and v <= 0 for m, v in zip(modes, v_nom, strict=True))),
    }


def peg_forces(rows: Sequence[dict[str, str]], task: str) -> tuple[np.ndarray, np.ndarray] | None:
    """On a peg task, |force| per step and axis (T, 2) N of :data:`PEG_FORCE_COLUMNS` and whether
    each is at the drive's cap (at or above ``PegConfig.max_force_n`` - 1 mN); ``None`` elsewhere."""
    if not task.startswith("peg") or not rows or any(k not in rows[0] for k in PEG_FORCE_COLUMNS):
        return None
    from online_gpis.tasks.peg.config import PegConfig

    f = np.abs(np.stack([_col(rows, k) for k in PEG_FORCE_COLUMNS], axis=1))  # (T, 2)
    return f, f >= PegConfig().max_force_n - 1e-3


def _drive_force_limit(rows: Sequence[dict[str, str]], task: str, free: np.ndarray,
                       pinned: np.ndarray) -> dict[str, int | float]:
    """On a peg task, from the force of :data:`PEG_FORCE_COLUMNS` (|value| per axis, at the cap
    when at or above ``PegConfig.max_force_n`` - 1 mN): the free-space values (both axes over the
    ``free`` steps, ``force_values``), how many are at the cap (``force_at_limit``) and their sum
    (``force_sum``, N), and the ``pinned`` steps with an axis at the cap
    (``pinned_force_at_limit``); ``{}`` elsewhere."""
    forces = peg_forces(rows, task)
    if forces is None:
        return {}
    f, at = forces
    return {"force_values": int(f[free].size), "force_at_limit": int(at[free].sum()),
            "force_sum": float(f[free].sum()), "pinned_force_at_limit": int(at[pinned].any(axis=1).sum())}


def tracking_errors(rows: Sequence[dict[str, str]], n_components: int) -> np.ndarray | None:
    """Mean tracked-component error per step (T,) m; ``None`` without a state estimate (no
    ``xe*`` columns) or when the estimate is the simulator's state (``estimator=true`` runs
    record ``xe*`` equal to ``x*``)."""
    if not rows or "xe0" not in rows[0]:
        return None
    x = robustness_table._floats(rows, "x")[:, : 3 * n_components]
    xe = robustness_table._floats(rows, "xe")[:, : 3 * n_components]
    if np.array_equal(x, xe):
        return None
    d = (x - xe).reshape(len(rows), n_components, 3)
    return np.linalg.norm(d, axis=-1).mean(axis=1)


def analyse(rows: Sequence[dict[str, str]], task: str,
            predict: robustness_table.Predict | None = None, threshold: float = 0.0,
            weights: dict[str, float] | None = None, collision_c: float | None = None) -> dict[str, Any]:
    """The per-step series and the episode's totals (see the module doc).

    Returns a dict with the series ``t``, ``distance``, ``contact``, ``free``, ``obstacle_label``
    (T,) (bool where it says so), ``track_error`` (T,) or ``None``, ``model_error`` (T,) (NaN
    where the transition into the step was not free or without a model), ``costs`` (name ->
    (T,) weighted term, :func:`cost_terms`; ``weights`` from :func:`cost_weights`, 1 when
    absent), and the totals.
    """
    n = robustness_table.components(task)
    T = len(rows)
    t = _col(rows, "t")
    contact = _col(rows, "in_contact", 0.0) > 0
    touching = robustness_table.in_contact(rows)  # the robot's own hook contacts too, if recorded
    free = ~touching & ~np.concatenate([[False], touching[:-1]])
    has_labels = bool(rows) and "min_label" in rows[0]
    min_label = _col(rows, "min_label") if has_labels else np.full(T, np.nan)
    if has_labels:  # a step without an update is not counted (as robustness_table does)
        free &= ~np.isnan(min_label)
    obstacle = ~np.isnan(min_label) & (min_label <= threshold)
    track = tracking_errors(rows, n)
    model = np.full(T, np.nan)
    if predict is not None:
        idx, err = robustness_table.one_step_error_matrix(rows, predict, n)
        model[idx + 1] = err.mean(axis=1)
    events = Counter(r.get("est_event", "") for r in rows)
    events.pop("", None)
    events.pop("ok", None)
    contact_runs = _stretches(contact)
    phantom = obstacle & free
    pinned = np.zeros(T, dtype=bool)
    if T > 1:
        pos = robustness_table._floats(rows, "x")[:, : 3 * n].reshape(T, n, 3)
        moved = np.linalg.norm(np.diff(pos, axis=0), axis=-1).max(axis=1)  # (T - 1,)
        pinned[1:] = contact[1:] & (moved < PINNED_M)
    pinned_runs = _stretches(pinned)
    force = _drive_force_limit(rows, task, free, pinned)
    j_c = _col(rows, "cost_J_c") if rows and "cost_J_c" in rows[0] else None
    pinned_colliding = (None if j_c is None or collision_c is None or collision_c <= 0
                        else int((pinned & (j_c >= (1 - 1e-6) * collision_c)).sum()))  # float32 means
    lag = _col(rows, "info_track_error_m") if rows and "info_track_error_m" in rows[0] else None
    robot = (_col(rows, "info_robot_hook_contact", 0.0) > 0
             if rows and "info_robot_hook_contact" in rows[0] else None)
    tools: dict[str, Any] = {}
    if lag is not None:
        lagging = lag > TOOL_LAG_M
        tools = {"tool_lag": lag, "tool_lag_steps": int(lagging.sum()),
                 "tool_lag_with_contact": int((lagging & contact).sum()),
                 "tool_lag_max_m": float(np.nanmax(lag))}
    if robot is not None:
        tools["robot_contact_steps"] = int(robot.sum())
    distance = _col(rows, "distance")
    far = int(np.nanargmax(distance)) if T and not np.isnan(distance).all() else None
    out: dict[str, Any] = {
        "t": t, "distance": distance, "contact": contact, "free": free,
        "obstacle_label": obstacle, "track_error": track, "model_error": model,
        "steps": T, "success": bool(T) and _col(rows, "success", 0.0)[-1] > 0,
        "final_distance": float(distance[-1]) if T else float("nan"),
        "farthest": None if far is None else float(distance[far]),
        "farthest_step": None if far is None else int(t[far]),
        "costs": cost_terms(rows, weights),
        "contact_steps": int(contact.sum()),
        "pinned": pinned,
        "pinned_steps": int(pinned.sum()),
        "longest_pinned": max((n_ for _, n_ in pinned_runs), default=0),
        "pinned_colliding": pinned_colliding,
        **force,
        **tools,
        "first_contact": int(t[contact_runs[0][0]]) if contact_runs else None,
        "longest_contact": max((n_ for _, n_ in contact_runs), default=0),
        "contact_stretches": len(contact_runs),
        "has_labels": has_labels,
        "free_steps": int(free.sum()),
        "phantom_steps": int(phantom.sum()),
        "first_phantom": int(t[np.flatnonzero(phantom)[0]]) if phantom.any() else None,
        "contact_obstacle_steps": int((obstacle & contact).sum()),
        "contact_label_sum": float(np.nansum(min_label[contact])),
        "contact_labelled_steps": int((contact & ~np.isnan(min_label)).sum()),
        "estimator_events": dict(events),
        "clipped": _clip_counts(rows),
        "tampc": tampc_modes(rows),
    }
    if track is not None:
        out.update(track_mean_m=float(track.mean()), track_max_m=float(track.max()),
                   track_lost_steps=int((track > LOST_M).sum()))
    finite = model[~np.isnan(model)]
    if finite.size:
        out.update(model_mean_m=float(finite.mean()), model_max_m=float(finite.max()),
                   model_transitions=int(finite.size))
    return out


def _mm(v: float) -> str:
    return f"{1e3 * v:.1f} mm"


def report(a: dict[str, Any], block: int = 50, header: str = "") -> str:
    """The text of :func:`analyse`'s result: the totals, then a timeline in blocks of steps."""
    lines = [header] if header else []
    outcome = "SUCCESS" if a["success"] else "FAILURE"
    lines.append(f"{outcome} after {a['steps']} steps, {100 * a['final_distance']:.1f} cm from the goal")
    if a["contact_steps"]:
        lines.append(f"contact: {a['contact_steps']} steps in {a['contact_stretches']} stretch(es), "
                     f"first at step {a['first_contact']}, longest {a['longest_contact']} steps")
    else:
        lines.append("contact: none")
    if a["contact_steps"]:
        lines.append(f"pinned: {a['pinned_steps']} of the {a['contact_steps']} contact steps moved less than "
                     f"{_mm(PINNED_M)}, longest stretch {a['longest_pinned']} steps"
                     + ("" if a.get("pinned_colliding") is None else
                        f"; J_c >= c on {a['pinned_colliding']} of them")
                     + ("" if "pinned_force_at_limit" not in a else
                        f"; the force at the drive's cap on {a['pinned_force_at_limit']}"))
    if a.get("force_values"):
        lines.append(f"drive force at its cap: {a['force_at_limit']} of {a['force_values']} free-space "
                     f"values ({100 * a['force_at_limit'] / a['force_values']:.1f} %; x3, x4; mean "
                     f"{a['force_sum'] / a['force_values']:.2f} N)")
    if a["has_labels"]:
        first = "" if a["first_phantom"] is None else f", first at step {a['first_phantom']}"
        share = 100 * a["phantom_steps"] / a["free_steps"] if a["free_steps"] else 0.0
        lines.append(f"phantom obstacles: {a['phantom_steps']} of {a['free_steps']} free-space steps "
                     f"({share:.1f} %) had an obstacle label{first}; {a['contact_obstacle_steps']} of "
                     f"the {a['contact_steps']} contact steps did"
                     + (f" (mean label there {a['contact_label_sum'] / a['contact_labelled_steps']:+.2f})"
                        if a["contact_labelled_steps"] else ""))
    else:
        lines.append("phantom obstacles: - (this method records no labels)")
    if a["track_error"] is not None:
        ev = ", ".join(f"{k} {v}" for k, v in sorted(a["estimator_events"].items())) or "none"
        lines.append(f"tracker: mean link error {_mm(a['track_mean_m'])} (max {_mm(a['track_max_m'])}), "
                     f"{a['track_lost_steps']} steps above {_mm(LOST_M)}; events other than ok: {ev}")
    else:
        lines.append("tracker: - (the simulator's state)")
    if "tool_lag_steps" in a:
        robot = ("; robot on the hook: " + str(a["robot_contact_steps"]) + " steps"
                 if "robot_contact_steps" in a else
                 "; the robot's own hook contacts are not recorded (scripts/replay_contacts.py)")
        lines.append(f"tools more than {100 * TOOL_LAG_M:.0f} cm behind their command: {a['tool_lag_steps']} "
                     f"steps ({a['tool_lag_with_contact']} with the rope on the hook), largest "
                     f"{100 * a['tool_lag_max_m']:.1f} cm{robot}")
    if "model_mean_m" in a:
        lines.append(f"nominal model, free space: one-step error {_mm(a['model_mean_m'])} mean, "
                     f"{_mm(a['model_max_m'])} max over {a['model_transitions']} transitions")
    if a.get("tampc"):
        m = a["tampc"]
        c = m["counts"]
        first = "never left nominal mode" if m["first_non_nominal"] is None else \
            f"first left nominal mode at step {m['first_non_nominal']}"
        lines.append(f"TAMPC modes: nominal {c['nominal']}, local {c['local']}, recovery {c['recovery']} "
                     f"steps; {first}; {m['recoveries']} recoveries; v_nom {_mm(m['v_nom'])} per step"
                     + (f"; {m['steps_without_v_nom']} local steps with v_nom 0 (no nominal motion seen: "
                        "the stuck test cannot fire)" if m["steps_without_v_nom"] else ""))
    if a["farthest"] is not None:
        lines.append(f"farthest from the goal: {100 * a['farthest']:.1f} cm at step {a['farthest_step']}")
    costs = a["costs"]
    if costs:
        lines.append("plan cost per step (MPPI-weighted over samples, times the term's weight; mean): "
                     + ", ".join(f"{_term(k)} {_mean(v)}" for k, v in costs.items()))
    if a["clipped"]:
        lines.append("clipped steps: " + ", ".join(f"{k} {v}" for k, v in a["clipped"].items()))
    cost_head = "".join(f" {_term(k)} |" for k in costs)
    lag = a.get("tool_lag")
    lag_head = "" if lag is None else f" tool lag > {100 * TOOL_LAG_M:.0f} cm |"
    lines += ["", "| steps | contact | phantom (free steps) | distance at end (cm) | tracker (mm) "
              "| model error (mm) |" + lag_head + cost_head,
              "|---|---:|---:|---:|---:|---:|" + "---:|" * (len(costs) + (lag is not None))]
    for s in range(0, a["steps"], block):
        sl = slice(s, min(s + block, a["steps"]))
        fr = a["free"][sl]
        ph = f"{int((a['obstacle_label'][sl] & fr).sum())} ({int(fr.sum())})" if a["has_labels"] else "-"
        tr = "-" if a["track_error"] is None else f"{1e3 * a['track_error'][sl].mean():.1f}"
        me = a["model_error"][sl]
        me = "-" if np.isnan(me).all() else f"{1e3 * np.nanmean(me):.1f}"
        lines.append(f"| {int(a['t'][sl][0])}-{int(a['t'][sl][-1])} | {int(a['contact'][sl].sum())} | {ph} "
                     f"| {100 * a['distance'][sl][-1]:.1f} | {tr} | {me} |"
                     + ("" if lag is None else f" {int((lag[sl] > TOOL_LAG_M).sum())} |")
                     + "".join(f" {_mean(v[sl])} |" for v in costs.values()))
    return "\n".join(lines)


def _mean(v: np.ndarray) -> str:
    """A cost term's mean over steps, '-' where no step has it (or its weight is unknown)."""
    v = v[~np.isnan(v)]
    return f"{v.mean():+.3g}" if v.size else "-"


def _term(name: str) -> str:
    w = COST_TERMS[name]
    return name if w is None else f"{w} {name}"


def plot(a: dict[str, Any], path: Path, title: str = "") -> Path:
    """Distance, contact and phantom labels, tracker and model error against the step."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 6.4), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots(3, 1, sharex=True)
    t = a["t"]
    ax[0].plot(t, 100 * a["distance"], color="C0")
    ax[0].set_ylabel("distance to goal (cm)")
    ax[0].set_title(title, fontsize=9)
    ax[1].fill_between(t, 0, a["contact"].astype(float), step="mid", color="C3", alpha=0.3,
                       label="in contact (simulator)")
    phantom = a["obstacle_label"] & a["free"]
    ax[1].plot(t[phantom], np.full(int(phantom.sum()), 0.5), "|", color="k", ms=10,
               label="obstacle label in free space")
    ax[1].set_yticks([])
    ax[1].legend(fontsize=8, loc="upper right")
    if a["track_error"] is not None:
        ax[2].plot(t, 1e3 * a["track_error"], color="C2", label="tracker: mean link error")
    if not np.isnan(a["model_error"]).all():
        ax[2].plot(t, 1e3 * a["model_error"], ".", color="C4", ms=3, label="model: one-step error (free)")
    ax[2].set_ylabel("mm")
    ax[2].set_xlabel("control step")
    if ax[2].lines:
        ax[2].legend(fontsize=8, loc="upper right")
    fig.savefig(path, dpi=110)
    return path


#: the totals :func:`pooled` sums over episodes; those of :data:`LABEL_KEYS` over the episodes
#: whose method records labels only (a TAMPC folder's free steps have no label to count)
POOLED_KEYS = ("steps", "contact_steps", "pinned_steps", "pinned_colliding", "force_values",
               "force_at_limit", "force_sum", "pinned_force_at_limit", "tool_lag_steps",
               "tool_lag_with_contact", "robot_contact_steps")
LABEL_KEYS = ("free_steps", "phantom_steps", "contact_steps", "contact_obstacle_steps",
              "contact_label_sum", "contact_labelled_steps")


def pooled(analyses: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """:func:`analyse`'s totals summed over episodes: ``episodes``, ``successes``, each of
    :data:`POOLED_KEYS` (with ``pinned_with_j_c`` / ``pinned_with_force``, the pinned steps of
    the episodes that have ``pinned_colliding`` / ``pinned_force_at_limit``), and each of
    :data:`LABEL_KEYS` as ``labelled_<key>`` over the episodes with labels; a key no episode has
    (or none with labels) is left out."""
    out: dict[str, Any] = {"episodes": len(analyses), "successes": sum(bool(a["success"]) for a in analyses)}
    for k in POOLED_KEYS:
        have = [a[k] for a in analyses if a.get(k) is not None]
        if have:
            out[k] = sum(have)
    # the pinned steps of the runs that know each of the pinned counts (their denominators)
    for k, name in (("pinned_colliding", "pinned_with_j_c"), ("pinned_force_at_limit", "pinned_with_force")):
        if k in out:
            out[name] = sum(a["pinned_steps"] for a in analyses if a.get(k) is not None)
    labelled = [a for a in analyses if a["has_labels"]]
    if labelled:
        out["labelled_episodes"] = len(labelled)
        for k in LABEL_KEYS:
            out[f"labelled_{k}"] = sum(a[k] for a in labelled)
    return out


def _share(k: int | float, n: int | float) -> str:
    return f"{k:.0f} of {n:.0f} ({100 * k / n:.1f} %)" if n else "-"


def summary_table(analyses: Sequence[dict[str, Any]], labels: Sequence[str]) -> str:
    """One line per episode, then the pooled totals (:func:`pooled`)."""
    lines = ["| run | outcome | steps | contact | pinned | phantom (free steps) | mean contact label "
             "| farthest (cm) |", "|---|---|---:|---:|---:|---:|---:|---:|"]
    for a, lab in zip(analyses, labels, strict=True):
        ph = f"{a['phantom_steps']} ({a['free_steps']})" if a["has_labels"] else "-"
        ml = (f"{a['contact_label_sum'] / a['contact_labelled_steps']:+.2f}"
              if a["contact_labelled_steps"] else "-")
        far = "-" if a["farthest"] is None else f"{100 * a['farthest']:.1f}"
        lines.append(f"| {lab} | {'success' if a['success'] else 'failure'} | {a['steps']} | "
                     f"{a['contact_steps']} | {a['pinned_steps']} | {ph} | {ml} | {far} |")
    t = pooled(analyses)
    pin = f"pinned: {_share(t['pinned_steps'], t['contact_steps'])} of the contact steps"
    if t.get("pinned_with_j_c"):
        pin += f", J_c >= c on {_share(t['pinned_colliding'], t['pinned_with_j_c'])} of those"
    if t.get("pinned_with_force"):
        at_cap = _share(t["pinned_force_at_limit"], t["pinned_with_force"])
        pin += f", the force at the drive's cap on {at_cap}"
    parts = [f"{t['successes']}/{t['episodes']} succeeded", f"{t['steps']} steps", pin]
    if "labelled_episodes" in t:
        of = ("" if t["labelled_episodes"] == t["episodes"]
              else f" (the {t['labelled_episodes']} runs with labels)")
        parts.append(f"phantom: {_share(t['labelled_phantom_steps'], t['labelled_free_steps'])} of the "
                     f"free-space steps{of}")
        n = t["labelled_contact_labelled_steps"]
        mean = f", mean label there {t['labelled_contact_label_sum'] / n:+.2f}" if n else ""
        share = _share(t["labelled_contact_obstacle_steps"], t["labelled_contact_steps"])
        parts.append(f"obstacle labels on {share} of the contact steps{of}" + mean)
    if "tool_lag_steps" in t:
        parts.append(f"tools more than {100 * TOOL_LAG_M:.0f} cm behind their command on "
                     f"{t['tool_lag_steps']} steps ({t['tool_lag_with_contact']} with the rope on the hook)"
                     + (f", robot on the hook on {t['robot_contact_steps']}"
                        if "robot_contact_steps" in t else ""))
    if t.get("force_values"):
        parts.append(f"drive force at its cap: {_share(t['force_at_limit'], t['force_values'])} of the "
                     f"free-space values (mean {t['force_sum'] / t['force_values']:.2f} N)")
    return "\n".join(lines) + "\n\npooled: " + "; ".join(parts)


def _read_run(run: Path) -> tuple[list[dict[str, str]], dict[str, Any], str, dict[str, Any] | None]:
    """(steps.csv rows, summary.json, task, config.json) of a run folder (SystemExit naming the
    problem when it is not one)."""
    steps = run / "steps.csv"
    status = void_reason(run)
    if status is not None:
        raise SystemExit(f"episode_report: {run} is void, its episode ended in an error: {status}")
    if not steps.is_file():
        raise SystemExit(f"episode_report: {steps} not found (a run folder has steps.csv)")
    rows = list(csv.DictReader(steps.open()))
    if not rows:
        raise SystemExit(f"episode_report: {steps} has no steps")
    summary_path = run / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    config_path = run / "config.json"
    config = json.loads(config_path.read_text()) if config_path.is_file() else None
    task = summary.get("task") or (config or {}).get("config", {}).get("task")
    if not task:
        raise SystemExit(f"episode_report: {run} names no task (summary.json or config.json)")
    return rows, summary, str(task), config


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, nargs="+",
                   help="a run folder (steps.csv, summary.json, config.json); several: one line each "
                   "and the pooled totals")
    p.add_argument("--block", type=int, default=50, help="steps per timeline row")
    p.add_argument("--label-threshold", type=float, default=0.0,
                   help="an update is an obstacle label when its min_label is at or below this")
    p.add_argument("--no-model", action="store_true", help="skip the nominal model's error")
    p.add_argument("--figure", type=Path, help="also draw the timeline to this PNG (one run folder)")
    args = p.parse_args(argv)
    if args.block < 1:
        raise SystemExit(f"episode_report: --block must be >= 1, got {args.block}")
    if len(args.run) > 1 and args.figure is not None:
        raise SystemExit("episode_report: --figure draws one episode; give one run folder")
    models: dict[str, robustness_table.Predict] = {}
    analyses, headers, runs = [], [], []
    for run in args.run:
        void = void_reason(run) if len(args.run) > 1 else None
        if void is not None:  # several folders: a void one is named and left out of the totals
            print(f"skipped {run}: void, its episode ended in an error: {void}")
            continue
        runs.append(run)
        rows, summary, task, config = _read_run(run)
        if not args.no_model and task not in models:
            models[task] = robustness_table.load_nominal(task)
        weights = None if config is None else cost_weights(config)
        c = None if config is None else config.get("config", config).get("cost", {}).get("c")
        analyses.append(analyse(rows, task, models.get(task), args.label_threshold, weights,
                                None if c is None else float(c)))
        condition = config_variant(run, summary) or ""
        headers.append(f"{task} / {summary.get('method', '?')} / seed {summary.get('seed', '?')}"
                       f"{' / ' + condition if condition else ''} ({run})")
    if len(args.run) > 1:
        if not analyses:
            raise SystemExit("episode_report: every run folder given is void")
        print(summary_table(analyses, [str(r) for r in runs]))
        return 0
    print(report(analyses[0], args.block, headers[0]))
    if args.figure is not None:
        print(f"figure: {plot(analyses[0], args.figure, headers[0])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
