"""Two variants of one (task, method) on the same seeds, side by side: what a change costs.

    python scripts/paired_seeds.py results/rope10 results/rope_tracked --task rope --method gpis \
        --variant-a state=true

Reads the finished trials of both sources (results folders or trials.csv files) of one variant
each (``--variant-a`` / ``--variant-b``, the bracketed labels of Table I; default: the defaults),
keeps the seeds both have, and prints per seed the outcome and steps of each, then the success
counts and, over the seeds where both succeeded, the mean step difference (B - A) with a 95 % t-interval.
"""

from __future__ import annotations

import argparse

from online_gpis.experiments.table import gather, row_variant, t_interval


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("a", help="results folder or trials.csv (variant A)")
    p.add_argument("b", help="results folder or trials.csv (variant B)")
    p.add_argument("--task", required=True)
    p.add_argument("--method", required=True)
    p.add_argument("--variant-a", default="",
                   help="the variant label of A's rows, as Table I prints it in brackets (e.g. "
                        "'state=true'; default: the task's and method's defaults)")
    p.add_argument("--variant-b", default="", help="the same for B")
    args = p.parse_args(argv)

    def pick(src: str, variant: str) -> dict[int, dict]:
        mine = [r for r in gather([src]) if r["task"] == args.task and r["method"] == args.method]
        rows = [r for r in mine if row_variant(r) == variant and r.get("status", "ok") == "ok"]
        found = {row_variant(r) for r in mine}
        if not rows:
            raise SystemExit(f"{src}: no finished {args.task}/{args.method} trial with variant "
                             f"{variant!r}; variants there: {sorted(found)}")
        return {int(r["seed"]): r for r in rows}

    a, b = pick(args.a, args.variant_a), pick(args.b, args.variant_b)
    seeds = sorted(set(a) & set(b))
    if not seeds:
        raise SystemExit(f"no seed of {args.task}/{args.method} is finished in both sources")
    print(f"{args.task} / {args.method}: A = {args.a}, B = {args.b}, {len(seeds)} common seeds\n")
    print("| seed | A | B |\n|---:|---|---|")

    def cell(r: dict) -> str:
        return f"{'success' if r['success'] else 'failure'} in {r['steps']}"

    for s in seeds:
        print(f"| {s} | {cell(a[s])} | {cell(b[s])} |")
    na = sum(bool(a[s]["success"]) for s in seeds)
    nb = sum(bool(b[s]["success"]) for s in seeds)
    both = [s for s in seeds if a[s]["success"] and b[s]["success"]]
    diff = [float(b[s]["steps"]) - float(a[s]["steps"]) for s in both]
    mean, half = t_interval(diff)
    print(f"\nsuccess: A {na}/{len(seeds)}, B {nb}/{len(seeds)}; steps where both succeed "
          f"({len(both)} seeds): A {sum(float(a[s]['steps']) for s in both) / max(len(both), 1):.1f}, "
          f"B {sum(float(b[s]['steps']) for s in both) / max(len(both), 1):.1f}, "
          f"B - A {mean:+.1f} ± {half:.1f} (95 % t)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
