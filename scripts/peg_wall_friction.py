"""Physics probe for Peg-I's long episodes: how a peg pressed on a wall slides under diagonal
pushes, for several wall frictions, and what eq. 2's ratio reads for each push.

    python scripts/peg_wall_friction.py --frictions 0.3,0.45,0.55,0.8

A wall at x = 0.1 (a 9 mm bar across y), the peg pushed onto it with u = (1, 0) for six steps,
then four pushes into it at different angles. Printed per push: how far the peg slid along the
wall (mm, against the commanded tangential displacement), the ratio |dX_real| / |dX_pred| of
eq. 2 and the reaction force. PyBullet combines the peg's (0.8) and the wall's lateral friction
by their product.
"""

from __future__ import annotations

import argparse

import numpy as np

from online_gpis.tasks.peg.env import make_peg_env
from online_gpis.tasks.peg.layout import Box, Layout

STEP_M = 0.03
WALL = Layout(
    name="probe-wall",
    hole=(0.4, 0.0),
    start=(0.0, 0.0),
    boxes=(Box(centre=(0.1, 0.0, 0.025), size=(0.009, 0.4, 0.02)),),
)
PUSHES = ((1.0, 1.0), (0.5, 1.0), (1.0, 0.5), (1.0, 0.2))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frictions", default="0.3,0.45,0.55,0.8", help="wall lateral frictions to try")
    args = p.parse_args(argv)
    print("| wall friction (x 0.8) | push u | slid along the wall (mm) | commanded (mm) | eq. 2 ratio | "
          "reaction (N) |\n|---|---|---:|---:|---:|---|")
    for wf in (float(v) for v in args.frictions.split(",")):
        env = make_peg_env(WALL, wall_friction=wf)
        obs, _ = env.reset(seed=0)
        for _ in range(6):
            obs, *_ = env.step(np.array([1.0, 0.0]))
        for u in PUSHES:
            prev = obs
            obs, *_ = env.step(np.array(u))
            d, pred = obs[:2] - prev[:2], STEP_M * np.array(u)
            ratio = np.linalg.norm(d) / np.linalg.norm(pred)
            print(f"| {wf} ({wf * 0.8:.2f}) | {u} | {d[1] * 1e3:.1f} | {pred[1] * 1e3:.1f} | {ratio:.2f} | "
                  f"({obs[3]:.1f}, {obs[4]:.1f}) |")
        env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
