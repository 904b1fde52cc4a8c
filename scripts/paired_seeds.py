"""Two variants of one (task, method) on the same seeds, side by side: what a change costs.

    python scripts/paired_seeds.py results/rope10 results/rope_tracked --task rope --method gpis \
        --variant-a state=true
    python scripts/paired_seeds.py results/rope_v2_gpis results/rope_v2_ablation --task rope \
        --method gpis --method-b gpis-no-uncertainty          # two methods on the same seeds

Reads the finished trials of both sources (results folders or trials.csv files; several per side,
comma-separated: ``results/robust_peg_fric2,results/robust_peg_fric2_b``) of one variant
each (``--variant-a`` / ``--variant-b``, the bracketed labels of Table I; default: the defaults),
keeps the seeds both have, and prints per seed the outcome and steps of each, then the success
counts and, over the seeds where both succeeded, the mean step difference (B - A) with a 95 % t-interval.
"""

from __future__ import annotations

import argparse
from typing import Any

from online_gpis.experiments.stats import mcnemar_p
from online_gpis.experiments.table import gather, row_variant, t_interval


def pick_variant(rows: list[dict[str, Any]], task: str, method: str, variant: str,
                 source: str = "") -> dict[int, dict[str, Any]]:
    """The finished trials of ``rows`` of one (task, method) and one variant label (as Table I
    prints it in brackets; "" the defaults), by seed. Raises SystemExit naming the variants
    there when none matches."""
    mine = [r for r in rows if r["task"] == task and r["method"] == method]
    got = [r for r in mine if row_variant(r) == variant and r.get("status", "ok") == "ok"]
    if not got:
        raise SystemExit(f"{source}: no finished {task}/{method} trial with variant "
                         f"{variant!r}; variants there: {sorted({row_variant(r) for r in mine})}")
    return {int(r["seed"]): r for r in got}


def paired(a: dict[int, dict[str, Any]], b: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """A against B on their common seeds (rows by seed, as :func:`pick_variant` returns).

    Returns ``seeds`` (sorted), ``success_a``/``success_b`` (counts), ``a_only``/``b_only``
    (seeds where only A / only B succeeded: McNemar's discordant pairs), ``both`` (seeds where
    both succeeded), ``steps_a``/``steps_b`` (mean steps there) and ``diff_mean``/``diff_half``
    (mean B - A steps there, with its 95 % t half-width) and ``mcnemar_p`` (McNemar's exact
    two-sided p of the discordant seeds)."""
    seeds = sorted(set(a) & set(b))
    ok_a = {s: bool(a[s]["success"]) for s in seeds}
    ok_b = {s: bool(b[s]["success"]) for s in seeds}
    both = [s for s in seeds if ok_a[s] and ok_b[s]]
    diff = [float(b[s]["steps"]) - float(a[s]["steps"]) for s in both]
    mean, half = t_interval(diff)
    n = max(len(both), 1)
    out = {
        "seeds": seeds, "success_a": sum(ok_a.values()), "success_b": sum(ok_b.values()),
        "a_only": [s for s in seeds if ok_a[s] and not ok_b[s]],
        "b_only": [s for s in seeds if ok_b[s] and not ok_a[s]], "both": both,
        "steps_a": sum(float(a[s]["steps"]) for s in both) / n,
        "steps_b": sum(float(b[s]["steps"]) for s in both) / n,
        "diff_mean": mean, "diff_half": half,
    }
    out["mcnemar_p"] = mcnemar_p(len(out["a_only"]), len(out["b_only"]))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("a", help="results folder or trials.csv (variant A); several, comma-separated, "
                   "for a condition that ran as several sweeps (seeds 0-4 and 5-9)")
    p.add_argument("b", help="the same for variant B")
    p.add_argument("--task", required=True)
    p.add_argument("--method", required=True)
    p.add_argument("--variant-a", default="",
                   help="the variant label of A's rows, as Table I prints it in brackets (e.g. "
                        "'state=true'; default: the task's and method's defaults)")
    p.add_argument("--variant-b", default="", help="the same for B")
    p.add_argument("--method-b", default=None,
                   help="B's method, when A and B are two methods on the same seeds (default: --method)")
    args = p.parse_args(argv)
    method_b = args.method if args.method_b is None else args.method_b

    def pick(src: str, method: str, variant: str) -> dict[int, dict]:
        try:
            rows = gather([s for s in src.split(",") if s])
        except (OSError, ValueError) as e:  # a missing source, or one that is not a results file
            raise SystemExit(f"paired_seeds: {e}") from None
        return pick_variant(rows, args.task, method, variant, src)

    a, b = pick(args.a, args.method, args.variant_a), pick(args.b, method_b, args.variant_b)
    stats = paired(a, b)
    seeds = stats["seeds"]
    methods = args.method if method_b == args.method else f"{args.method} (A) against {method_b} (B)"
    if not seeds:
        raise SystemExit(f"no seed of {args.task}/{methods} is finished in both sources")
    print(f"{args.task} / {methods}: A = {args.a}, B = {args.b}, {len(seeds)} common seeds\n")
    print("| seed | A | B |\n|---:|---|---|")

    def cell(r: dict) -> str:
        return f"{'success' if r['success'] else 'failure'} in {r['steps']}"

    for s in seeds:
        print(f"| {s} | {cell(a[s])} | {cell(b[s])} |")
    nb = len(stats["both"])
    if nb == 0:
        steps = "no seed where both succeed"
    else:
        half = "no CI" if nb == 1 else f"± {stats['diff_half']:.1f} (95 % t)"
        steps = (f"steps where both succeed ({nb} seed{'s' if nb > 1 else ''}): A {stats['steps_a']:.1f}, "
                 f"B {stats['steps_b']:.1f}, B - A {stats['diff_mean']:+.1f} {half}")
    print(f"\nsuccess: A {stats['success_a']}/{len(seeds)}, B {stats['success_b']}/{len(seeds)}; {steps}; "
          f"only A {len(stats['a_only'])}, only B {len(stats['b_only'])}: "
          f"McNemar exact p = {stats['mcnemar_p']:.2g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
