"""Robustness tables (issue 24): one table per task, a row per (perturbation, method).

    python scripts/robustness_table.py results/robust_rope_nominal results/robust_rope_mass2 \
        results/robust_rope_stiff10 --out docs/results/robustness

Sources are sweep folders (``online-gpis sweep ... --set env.<perturbation>``), Table I
``trials.csv`` files, or this script's own ``robustness_trials.csv`` (so committed trial files
regenerate the tables). A trial's *condition* is its row label (the ``env.*`` settings that differ
from the task's defaults; "nominal" for none). Per condition and method:

* success with a 95 % Wilson interval, and the mean steps given success (95 % t), over the trials
  that finished (a trial whose status is error, e.g. an unstable simulation, is *void*: counted
  beside the rate and left out of every statistic);
* the nominal model's one-step error under the shift: the shipped MLP's prediction from each
  recorded free-space transition of the simulator's state (``x*`` columns of steps.csv; row t holds
  u_t and the state after it, so (state of row t, u of row t+1) -> state of row t+1, both rows
  out of contact), the mean Euclidean error per component (link centre, or the peg's hand), mm;
* the share of free-space steps labelled obstacle: steps whose transition was out of contact in
  the simulator (``in_contact`` 0 in the step and the one before, and on the rope
  ``info_robot_hook_contact`` 0 too where the run records it) and whose GPIS update held a
  label at or below ``--label-threshold`` (``min_label``; 0: on or inside an obstacle), and the
  same share split into the steps whose command the robot cut (workspace, IK, control bound: the
  model predicts the commanded motion, so a cut step can read as an obstacle without one) and
  the others, over the trials whose steps.csv flags the cuts;
* the phantom obstacle volume of ``summary.json["surface"]`` (the method's own region, cm^3, or
  cm^2 on a planar grid), median over the trials that have it;
* against the nominal condition on the common seeds (``scripts/paired_seeds.py``): seeds that
  only the nominal / only the perturbed condition solved, McNemar's exact p, and the mean step
  difference where both succeeded.

Metrics that need a trial's folder (the error, the labels) are "-" for trials.csv rows.

With ``--out`` it also draws ``robustness.png``: success (95 % Wilson bars) against each
setting's size, a panel per task and setting, the nominal condition at the setting's default.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from online_gpis.experiments.table import gather, row_variant, t_interval, wilson_interval

_HERE = Path(__file__).resolve().parent
_SPEC = importlib.util.spec_from_file_location("paired_seeds", _HERE / "paired_seeds.py")
paired_seeds = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(paired_seeds)

#: the condition label of a trial with no perturbation
NOMINAL = "nominal"
#: the per-trial columns of ``robustness_trials.csv``
TRIAL_COLUMNS = ("task", "method", "condition", "seed", "success", "steps", "error_sum_m",
                 "error_n", "free_steps", "free_obstacle_steps", "free_clipped_steps",
                 "free_clipped_obstacle_steps", "phantom", "status")
#: components per task (the GPIS's: 25 rope links, the peg's hand)
COMPONENTS = {"rope": 25}

Predict = Callable[[np.ndarray, np.ndarray], np.ndarray]


def components(task: str) -> int:
    """How many R^3 components lead the task's state (rope 25, the others 1)."""
    return COMPONENTS.get(task, 1)


def load_nominal(task: str) -> Predict:
    """The shipped nominal model of ``task`` as ``predict(X (B, nx), u (B, nu)) -> (B, nx)``,
    float64 numpy in and out."""
    import torch

    if task == "rope":
        from online_gpis.dynamics.rope import load_rope_dynamics

        model: Any = load_rope_dynamics(dtype=torch.float64)
    else:
        from online_gpis.dynamics.peg import load_peg_dynamics

        model = load_peg_dynamics(dtype=torch.float64)

    def predict(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return model.predict(torch.as_tensor(x), torch.as_tensor(u)).numpy()

    return predict


def _floats(rows: Sequence[dict[str, str]], prefix: str) -> np.ndarray:
    keys = sorted((k for k in rows[0] if k.startswith(prefix) and k[len(prefix):].isdigit()),
                  key=lambda k: int(k[len(prefix):]))
    vals = [[float(r[k]) for k in keys] for r in rows]
    return np.array(vals, dtype=np.float64).reshape(len(rows), len(keys))  # (T, len(keys))


def free_transitions(rows: Sequence[dict[str, str]], predict: Predict, n_components: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A run's free-space transitions and the nominal model's prediction of each:
    ``(rows (F,), x_t (F, n, 3), x_t+1 (F, n, 3), f(x_t, u_t+1) (F, n, 3))`` over the first
    ``n_components`` R^3 blocks of the state, where transition i goes from row ``rows[i]`` to the
    next, both out of contact (``rows``: steps.csv as ``csv.DictReader`` rows; the control is the
    one the controller was told of: ``ua*`` in an ``observe_action="applied"`` run, else ``u*``)."""
    n = n_components
    empty = np.zeros((0, n, 3))
    if len(rows) < 2:
        return np.zeros(0, dtype=int), empty, empty, empty
    x, u = _floats(rows, "x"), _floats(rows, "ua" if "ua0" in rows[0] else "u")  # (T, nx), (T, nu)
    contact = in_contact(rows)
    free = ~contact[:-1] & ~contact[1:]  # (T - 1,)
    if not free.any():
        return np.zeros(0, dtype=int), empty, empty, empty
    pred = predict(x[:-1][free], u[1:][free])  # (F, nx)
    k = 3 * n
    return (np.flatnonzero(free), x[:-1][free][:, :k].reshape(-1, n, 3),
            x[1:][free][:, :k].reshape(-1, n, 3), pred[:, :k].reshape(-1, n, 3))


def one_step_error_matrix(rows: Sequence[dict[str, str]], predict: Predict,
                           n_components: int) -> tuple[np.ndarray, np.ndarray]:
    """The nominal model's one-step position errors on a run's free-space transitions
    (:func:`free_transitions`): ``(rows (F,), errors (F, n_components) m)``, the error per
    component ``|| x_t+1 - f(x_t, u_t+1) ||``."""
    idx, _, nxt, pred = free_transitions(rows, predict, n_components)
    return idx, np.linalg.norm(nxt - pred, axis=-1)


def motion_ratio_matrix(rows: Sequence[dict[str, str]], predict: Predict, n_components: int,
                        min_pred_disp: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 2's ratio without gamma on a run's free-space transitions (:func:`free_transitions`):
    ``(rows (F,), ratios (F, n_components))``, the observed displacement over the predicted one,
    ``|x_t+1 - x_t| / |f(x_t, u) - x_t|``, NaN where the prediction moves ``min_pred_disp`` (m)
    or less (0/0). 1 where the world does what the model says; a label ``min(gamma r, 1)`` at or
    below 0.5 (a predicted point at or below 0) needs ``r <= 0.5 / gamma``."""
    idx, x_t, nxt, pred = free_transitions(rows, predict, n_components)
    d_pred = np.linalg.norm(pred - x_t, axis=-1)
    moving = d_pred > min_pred_disp
    ratio = np.full(d_pred.shape, np.nan)
    ratio[moving] = np.linalg.norm(nxt - x_t, axis=-1)[moving] / d_pred[moving]
    return idx, ratio


def motion_ratios(rows: Sequence[dict[str, str]], predict: Predict, n_components: int,
                  min_pred_disp: float = 1e-6) -> np.ndarray:
    """:func:`motion_ratio_matrix`'s ratios where defined, as one array (R,)."""
    r = motion_ratio_matrix(rows, predict, n_components, min_pred_disp)[1].ravel()
    return r[~np.isnan(r)]


def one_step_errors(rows: Sequence[dict[str, str]], predict: Predict, n_components: int) -> np.ndarray:
    """:func:`one_step_error_matrix`'s errors as one array (F * n_components,) m."""
    return one_step_error_matrix(rows, predict, n_components)[1].ravel()


#: steps.csv columns that flag a command the robot did not execute as given (the rope's IK
#: and workspace limits, the control bound)
CLIP_COLUMNS = ("info_ik_clipped", "info_workspace_clipped", "info_u_clipped")


#: the steps.csv columns of the simulator's contact truth: ``in_contact`` (the task's, the rope's
#: on the hook at the step's end), and where a run records them the robot's own (the rope task's
#: arms on the hook) and the counts of the step's physics substeps with either on the hook
CONTACT_COLUMNS = ("in_contact", "info_robot_hook_contact", "info_rope_hook_substeps",
                   "info_robot_hook_substeps")


def in_contact(rows: Sequence[dict[str, str]]) -> np.ndarray:
    """(T,) bool: a step in contact by any of :data:`CONTACT_COLUMNS` the rows have: the rope or
    the robot on the hook at the step's end, or at any of its physics substeps (runs made before
    ``info_robot_hook_contact`` and ``info_rope_hook_substeps`` existed hold ``in_contact``
    only, the rope at the step's end)."""
    out = np.zeros(len(rows), dtype=bool)
    for k in CONTACT_COLUMNS:
        if rows and k in rows[0]:
            out |= np.array([r[k] not in (None, "") and float(r[k]) > 0 for r in rows])
    return out


def clipped(row: dict[str, str]) -> bool:
    """Whether the step's command was clipped (any of :data:`CLIP_COLUMNS`)."""
    return any(row.get(k) not in (None, "") and float(row[k]) > 0 for k in CLIP_COLUMNS)


def free_space_labels(rows: Sequence[dict[str, str]], threshold: float = 0.0,
                      only_clipped: bool = False) -> tuple[int, int]:
    """(free-space steps labelled obstacle, free-space steps) of a run: a step is in free space
    when it and the step before are out of contact (``in_contact``), labelled obstacle when its
    ``min_label`` is at or below ``threshold``; (0, 0) for a method that records no labels.
    ``only_clipped`` counts the steps whose command was clipped (:func:`clipped`) only: the
    nominal model predicts the commanded motion, so those read as obstacles without one."""
    if not rows or "min_label" not in rows[0]:
        return 0, 0
    contact = in_contact(rows)
    labelled = free = 0
    for t, r in enumerate(rows):
        if contact[t] or (t > 0 and contact[t - 1]) or r.get("min_label") in (None, ""):
            continue
        if only_clipped and not clipped(r):
            continue
        free += 1
        labelled += float(r["min_label"]) <= threshold
    return labelled, free


def phantom(summary: dict[str, Any]) -> float | None:
    """The phantom obstacle volume (cm^3; cm^2 on a planar grid) of the method's own region in
    ``summary["surface"]`` (a dict or its JSON text), ``None`` without one."""
    s = summary.get("surface")
    if isinstance(s, str) and s:
        try:
            s = json.loads(s)
        except ValueError:
            return None
    if not isinstance(s, dict):
        return None
    region = s.get(str(s.get("region", "L")))
    if not isinstance(region, dict):
        return None
    if region.get("phantom_m3") is not None:
        return float(region["phantom_m3"]) * 1e6
    if region.get("phantom_m2") is not None:
        return float(region["phantom_m2"]) * 1e4
    return None


def trial_record(row: dict[str, Any], folder: Path | None, predict: Predict | None,
                 threshold: float) -> dict[str, Any]:
    """One trial's row of ``robustness_trials.csv`` from its summary row (and folder)."""
    task = str(row["task"])
    status = str(row.get("status") or "ok")
    ok = status == "ok"  # an error trial (e.g. an unstable simulation) is void: no outcome, no steps
    rec: dict[str, Any] = {
        "task": task, "method": str(row["method"]), "condition": row_variant(row) or NOMINAL,
        "seed": int(row["seed"]),
        "success": ok and bool(row["success"]) and str(row["success"]) != "False",
        "steps": int(float(row["steps"])) if ok else 0, "error_sum_m": "", "error_n": "",
        "free_steps": "", "free_obstacle_steps": "", "free_clipped_steps": "",
        "free_clipped_obstacle_steps": "", "phantom": phantom(row) if ok else None, "status": status,
    }
    steps = folder / "steps.csv" if folder is not None and ok else None
    if steps is not None and steps.is_file():
        rows = list(csv.DictReader(steps.open()))
        if predict is not None:
            err = one_step_errors(rows, predict, components(task))
            rec["error_sum_m"], rec["error_n"] = float(err.sum()), int(err.size)
        lab, free = free_space_labels(rows, threshold)
        if "min_label" in (rows[0] if rows else {}):
            rec["free_obstacle_steps"], rec["free_steps"] = lab, free
            if any(k in rows[0] for k in CLIP_COLUMNS):  # else unknown, not "never clipped"
                lab, free = free_space_labels(rows, threshold, only_clipped=True)
                rec["free_clipped_obstacle_steps"], rec["free_clipped_steps"] = lab, free
    return rec


def read_sources(sources: Sequence[str | Path], threshold: float = 0.0,
                 models: dict[str, Predict] | None = None) -> list[dict[str, Any]]:
    """Per-trial records from results folders, Table I trials.csv files and this script's own
    ``robustness_trials.csv`` files. ``models``: a predict per task (loaded on first use).

    Raises:
        ValueError: the same (task, method, condition, seed) comes twice.
    """
    models = {} if models is None else models
    out: list[dict[str, Any]] = []
    seen: dict[tuple[str, str, str, int], str] = {}
    for src in map(Path, sources):
        if src.is_file() and "condition" in (src.open().readline().strip().split(",")):
            recs = [_typed(r) for r in csv.DictReader(src.open())]
        else:
            recs = []
            for row in gather([src]):
                folder = src / row["dir"] if src.is_dir() and row.get("dir") else None
                task = str(row["task"])
                if folder is not None and task not in models:
                    models[task] = load_nominal(task)
                recs.append(trial_record(row, folder, models.get(task), threshold))
        for r in recs:
            key = (r["task"], r["method"], r["condition"], r["seed"])
            if key in seen:
                raise ValueError(f"trial {key} comes from {seen[key]} and {src}")
            seen[key] = str(src)
            out.append(r)
    return out


def _typed(r: dict[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = dict(r)
    out["seed"], out["steps"] = int(r["seed"]), int(float(r["steps"] or 0))
    out["status"] = r.get("status") or "ok"  # files written before the column: every trial ok
    out["success"] = r["success"] in ("True", "true", "1")
    out["phantom"] = float(r["phantom"]) if r.get("phantom") not in (None, "") else None
    for k in ("error_sum_m", "error_n", "free_steps", "free_obstacle_steps", "free_clipped_steps",
              "free_clipped_obstacle_steps"):
        out[k] = "" if r.get(k) in (None, "") else float(r[k])
    return out


def summarise(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (task, condition, method): the statistics of the module doc (``paired``:
    :func:`paired_seeds.paired` against the nominal condition, ``None`` for it or without it)."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["task"], r["condition"], r["method"]), []).append(r)
    rows = []
    for (task, cond, method), every in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1] != NOMINAL,
                                                                           kv[0][1], kv[0][2])):
        recs = [r for r in every if r.get("status", "ok") == "ok"]  # void trials counted apart
        k, n = sum(r["success"] for r in recs), len(recs)
        lo, hi = wilson_interval(k, n)
        steps = [float(r["steps"]) for r in recs if r["success"]]
        mean, half = t_interval(steps)
        with_err = [r for r in recs if r["error_n"] not in ("", None) and float(r["error_n"]) > 0]
        err_n = sum(float(r["error_n"]) for r in with_err)
        error_mm = 1e3 * sum(float(r["error_sum_m"]) for r in with_err) / err_n if err_n else None
        with_lab = [r for r in recs if r["free_steps"] not in ("", None)]
        free = sum(float(r["free_steps"]) for r in with_lab)
        share = sum(float(r["free_obstacle_steps"]) for r in with_lab) / free if free else None
        # the split over the trials that know their clipped steps, from their own counts
        with_clip = [r for r in with_lab if r.get("free_clipped_steps") not in ("", None)]
        clip_free = sum(float(r["free_clipped_steps"]) for r in with_clip)
        clip_lab = sum(float(r["free_clipped_obstacle_steps"]) for r in with_clip)
        split_free = sum(float(r["free_steps"]) for r in with_clip)
        split_lab = sum(float(r["free_obstacle_steps"]) for r in with_clip)
        ph = [r["phantom"] for r in recs if r["phantom"] is not None]
        pair = None
        nominal = [r for r in groups.get((task, NOMINAL, method), []) if r.get("status", "ok") == "ok"]
        if cond != NOMINAL and nominal:
            a = {int(r["seed"]): r for r in nominal}
            b = {int(r["seed"]): r for r in recs}
            if set(a) & set(b):
                pair = paired_seeds.paired(a, b)  # with McNemar's exact p
        rows.append({
            "task": task, "condition": cond, "method": method, "trials": n, "successes": k,
            "void": len(every) - n,
            "success_lo": lo, "success_hi": hi, "steps_mean": mean, "steps_half": half,
            "error_mm": error_mm, "free_obstacle_share": share, "free_steps": free,
            "free_clipped_steps": clip_free if with_clip else None,
            "free_clipped_obstacle_steps": clip_lab if with_clip else None,
            "split_free_steps": split_free if with_clip else None,
            "split_free_obstacle_steps": split_lab if with_clip else None,
            "phantom_median": float(np.median(ph)) if ph else None, "phantom_trials": len(ph),
            "paired": pair,
        })
    return rows


def _num(v: float | None, fmt: str) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The tables, one per task (the nominal rows first)."""
    out = []
    for task in dict.fromkeys(r["task"] for r in rows):
        out += [f"### {task}", "",
                "| condition | method | success (95 % Wilson) | steps given success | one-step error (mm) "
                "| free-space steps labelled obstacle | phantom (median) | vs nominal (same seeds) |",
                "|---|---|---|---:|---:|---:|---:|---|"]
        for r in (x for x in rows if x["task"] == task):
            succ = (f"{r['successes']}/{r['trials']} [{_num(r['success_lo'], '.2f')}, "
                    f"{_num(r['success_hi'], '.2f')}]")
            if r.get("void"):
                succ += f" + {r['void']} void"
            steps = _num(r["steps_mean"], ".1f") + (
                f" ± {r['steps_half']:.1f}" if not math.isnan(r["steps_half"]) else "")
            share = "-" if r["free_obstacle_share"] is None else (
                f"{100 * r['free_obstacle_share']:.1f} % of {r['free_steps']:.0f}")
            cf = r.get("free_clipped_steps")
            if share != "-" and cf:  # the clipped steps' share, and the others' (same trials)
                cl = r["free_clipped_obstacle_steps"]
                rest = r["split_free_steps"] - cf
                other = (f"{100 * (r['split_free_obstacle_steps'] - cl) / rest:.1f} % of {rest:.0f}"
                         if rest else "-")
                share += f" (clipped {100 * cl / cf:.1f} % of {cf:.0f}, others {other})"
            ph = "-" if r["phantom_median"] is None else f"{r['phantom_median']:.1f} ({r['phantom_trials']})"
            p = r["paired"]
            if p is None:
                vs = "-"
            else:
                d = "" if math.isnan(p["diff_mean"]) else f"; steps {p['diff_mean']:+.1f}" + (
                    f" ± {p['diff_half']:.1f}" if not math.isnan(p["diff_half"]) else "")
                vs = (f"{len(p['seeds'])} seeds: only nominal {len(p['a_only'])}, only this "
                      f"{len(p['b_only'])} (McNemar p {p['mcnemar_p']:.2g}){d}")
            out.append(f"| {r['condition']} | {r['method']} | {succ} | {steps} | "
                       f"{_num(r['error_mm'], '.2f')} | {share} | {ph} | {vs} |")
        out.append("")
    if any(r.get("void") for r in rows):
        out += ["A *void* trial ended in an error (status error in its folder: for example MuJoCo "
                "reported an unstable simulation and reset its state). It is left out of every "
                "column, the paired comparison included; `online-gpis sweep ... --retry-errors` "
                "runs it again.", ""]
    return "\n".join(out)


def setting_of(condition: str) -> tuple[str, str] | None:
    """``(key, value)`` of a one-setting ``env.*`` condition ("env.link_mass_scale=2" ->
    ("env.link_mass_scale", "2")); ``None`` for the nominal one or a condition of several."""
    if condition == NOMINAL or ", " in condition or "=" not in condition:
        return None
    key, value = condition.split("=", 1)
    return (key.strip(), value.strip()) if key.startswith("env.") else None


#: settings whose default (``None``) means another field's value: the world's nominal value
INHERITED = {"env.hook_friction": "env.friction.0"}


def default_value(task: str, key: str) -> str:
    """The task's default of ``key`` (``env.a.b``, a field of its env config) as override text
    ("1.0", "none"); a setting of :data:`INHERITED` gives the value it falls back to."""
    if task == "rope":
        from online_gpis.tasks.rope.config import RopeConfig

        obj: Any = RopeConfig()
    else:
        from online_gpis.tasks.peg.config import PegConfig

        obj = PegConfig()
    try:
        for part in INHERITED.get(key, key).split(".")[1:]:
            obj = obj[int(part)] if part.isdigit() else getattr(obj, part)
    except (AttributeError, IndexError, TypeError):
        return "default"  # not a field of the env config (e.g. a layout's own option)
    if isinstance(obj, bool):
        return str(obj).lower()
    return "none" if obj is None else str(obj)


def _as_float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def figure_panels(rows: Sequence[dict[str, Any]],
                  default: Callable[[str, str], str] = default_value) -> list[dict[str, Any]]:
    """The figure's panels: per (task, setting), the nominal condition at the setting's default
    and each of its values, a series per method of ``(x, rate, lo, hi)`` points sorted by x.

    x is the value itself where every value (the default too) is a number, else its position in
    ``labels`` (nominal first). Conditions of several settings are left out."""
    by_key: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        st = setting_of(r["condition"])
        if st is not None:
            by_key.setdefault((r["task"], st[0]), []).append(r)
    panels = []
    for (task, key), rs in by_key.items():
        nominal = [r for r in rows if r["task"] == task and r["condition"] == NOMINAL]
        base = default(task, key)

        def same(v: str, base: str = base) -> bool:  # a value that is the default itself
            a, b = _as_float(v), _as_float(base)
            return v == base or (a is not None and a == b)

        rs = [r for r in rs if not same(setting_of(r["condition"])[1])]  # type: ignore[index]
        if not rs:
            continue
        values = [base] + sorted({setting_of(r["condition"])[1] for r in rs},  # type: ignore[index]
                                 key=lambda v: (_as_float(v) is None, _as_float(v) or 0.0, v))
        numeric = all(_as_float(v) is not None for v in values)
        x_of = {v: (_as_float(v) if numeric else float(i)) for i, v in enumerate(values)}
        series: dict[str, list[tuple[float, float, float, float]]] = {}
        for r in nominal + rs:
            v = base if r["condition"] == NOMINAL else setting_of(r["condition"])[1]  # type: ignore[index]
            rate = r["successes"] / r["trials"]
            series.setdefault(r["method"], []).append((float(x_of[v]), rate, r["success_lo"],
                                                       r["success_hi"]))
        panels.append({"task": task, "key": key, "numeric": numeric, "labels": values,
                       "x": [x_of[v] for v in values],
                       "series": {m: sorted(pts) for m, pts in series.items()}})
    return panels


def plot(rows: Sequence[dict[str, Any]], path: Path,
         default: Callable[[str, str], str] = default_value) -> Path | None:
    """Success (95 % Wilson bars) against the perturbation's size, a panel per task and
    setting, the nominal condition at the setting's default (dotted line); ``None`` (no file)
    when no condition is a single ``env.*`` setting."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    panels = figure_panels(rows, default)
    if not panels:
        path.unlink(missing_ok=True)  # an older figure would describe other rows
        return None
    ncol = min(3, len(panels))
    nrow = -(-len(panels) // ncol)
    fig = Figure(figsize=(4.2 * ncol, 3.2 * nrow), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    methods = sorted({m for p in panels for m in p["series"]})
    for ax, p in zip(axes, panels, strict=False):
        for i, m in enumerate(methods):
            pts = p["series"].get(m)
            if not pts:
                continue
            x, rate, lo, hi = (np.array(c, dtype=float) for c in zip(*pts, strict=True))
            # the methods side by side at each x, so that their bars do not hide each other
            span = (max(p["x"]) - min(p["x"])) or 1.0 if p["numeric"] else 1.0
            shift = 0.015 * span * (i - (len(methods) - 1) / 2)
            ax.errorbar(x + shift, rate, yerr=[np.maximum(rate - lo, 0), np.maximum(hi - rate, 0)],
                        marker="o", capsize=3, color=f"C{i}", label=m)
        ax.axvline(p["x"][0], color="0.6", ls=":", lw=1)
        ax.set_title(f"{p['task']}: {p['key'].removeprefix('env.')}", fontsize=9)
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel("success rate")
        if not p["numeric"]:
            ax.set_xticks(p["x"], [f"{v} (nominal)" if j == 0 else v for j, v in enumerate(p["labels"])])
            ax.set_xlim(-0.5, len(p["x"]) - 0.5)
        else:
            ax.set_xlabel(f"value (nominal {p['labels'][0]}, dotted)")
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    handles = [Line2D([], [], color=f"C{i}", marker="o", label=m) for i, m in enumerate(methods)]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(methods), fontsize=8)
    fig.savefig(path, dpi=110)
    return path


def write_trials(records: Sequence[dict[str, Any]], path: Path) -> Path:
    """``robustness_trials.csv``: one row per trial (:data:`TRIAL_COLUMNS`)."""
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=TRIAL_COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in records:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in TRIAL_COLUMNS})
    return path


def _seed_range(text: str) -> range:
    """"A-B" (inclusive) or "A" as a range of seeds."""
    a, dash, b = text.partition("-")
    try:
        lo, hi = int(a), int(b if dash else a)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be A-B or A, got {text!r}") from None
    if hi < lo:
        raise argparse.ArgumentTypeError(f"seeds {text!r}: the last is below the first")
    return range(lo, hi + 1)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sources", nargs="+", help="results folders, trials.csv or robustness_trials.csv")
    p.add_argument("--label-threshold", type=float, default=0.0,
                   help="a step is labelled obstacle when its min_label is at or below this")
    p.add_argument("--seeds", type=_seed_range, default=None, metavar="A-B",
                   help="only these seeds (e.g. 0-9: the nominal rope condition as the first 10 "
                   "of the 30-trial scene-v2 rows)")
    p.add_argument("--out", type=Path, help="folder for robustness.md, robustness_trials.csv and "
                   "robustness.png (success against each setting's size)")
    args = p.parse_args(argv)
    records = read_sources(args.sources, args.label_threshold)
    if args.seeds is not None:
        records = [r for r in records if r["seed"] in args.seeds]
    if not records:
        seeds = "" if args.seeds is None else (
            f" with seeds {args.seeds.start}-{args.seeds.stop - 1}")
        raise SystemExit("no finished trials" + seeds + " in " + ", ".join(args.sources))
    rows = summarise(records)
    text = markdown(rows)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "robustness.md").write_text(text)
        write_trials(records, args.out / "robustness_trials.csv")
        fig = plot(rows, args.out / "robustness.png")
        if fig is not None:
            print(f"figure: {fig}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
