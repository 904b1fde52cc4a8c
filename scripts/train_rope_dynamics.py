"""Re-create the shipped rope dynamics: floating-gripper free-space data, then the paper's MLP.

    OMP_NUM_THREADS=2 python scripts/train_rope_dynamics.py --traj 1500 --steps 40 --seed 0 \
        --save-data data/rope_freespace.npz

writes ``--out`` (default ``src/online_gpis/dynamics/weights/rope_mlp.pt``) and a json beside it
with the command, seed, data size, the one-step and 25-step open-loop errors on held-out
trajectories, timings and package versions. ``--data`` trains on a data file written by an
earlier ``--save-data`` run instead of simulating again.
"""

from __future__ import annotations

import argparse
import json
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from online_gpis.dynamics.mlp import TrainConfig, train_mlp
from online_gpis.dynamics.rope import (
    N_LINKS,
    ROPE_MLP_CONFIG,
    ROPE_WEIGHTS,
    RopeDynamics,
    relative_targets,
)


def open_loop_error(model: RopeDynamics, X: np.ndarray, u: np.ndarray, episode: np.ndarray,
                    horizon: int) -> dict[str, float]:
    """Mean and max per-link error (m) after ``horizon`` open-loop steps from each episode's start."""
    starts, errs = [], []
    for e in np.unique(episode):
        idx = np.nonzero(episode == e)[0]
        if len(idx) > horizon:
            starts.append(idx[0])
    if not starts:
        return {"mean_m": float("nan"), "max_m": float("nan"), "episodes": 0}
    s = np.array(starts)
    x = torch.from_numpy(X[s]).float()
    with torch.no_grad():
        for k in range(horizon):
            x = model(x, torch.from_numpy(u[s + k]).float())
    true = torch.from_numpy(X[s + horizon]).float()
    d = (x[:, : 3 * N_LINKS] - true[:, : 3 * N_LINKS]).unflatten(-1, (N_LINKS, 3)).norm(dim=-1)
    errs = d.numpy()
    return {"mean_m": float(errs.mean()), "max_m": float(errs.max()), "episodes": len(s)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--traj", type=int, default=1500, help="free-space trajectories")
    parser.add_argument("--steps", type=int, default=40, help="control steps per trajectory")
    parser.add_argument("--seed", type=int, default=0, help="seeds data and training")
    parser.add_argument(
        "--step-limit", type=float, default=0.035,
        help="largest gripper move per step (m, norm): 0.035 covers the env's +-0.02 m box per axis",
    )
    parser.add_argument("--epochs", type=int, default=60)
    parser.add_argument("--batch-size", type=int, default=512)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROPE_WEIGHTS, help="weights file (.pt)")
    parser.add_argument("--save-data", type=Path, default=None, help="also write the data (.npz)")
    parser.add_argument("--data", type=Path, default=None, help="train on this .npz instead")
    cli_args = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(cli_args)
    torch.set_num_threads(args.threads)

    t0 = time.time()
    if args.data is not None:
        blob = np.load(args.data)
        X, u, X_next, episode = blob["X"], blob["u"], blob["X_next"], blob["episode"]
        n_traj, steps, data_seed = int(blob["traj"]), int(blob["steps"]), int(blob["seed"])
        args.step_limit = float(blob["step_limit"])
    else:
        from online_gpis.tasks.rope.data import collect_rope_dynamics

        n_traj, steps, data_seed = args.traj, args.steps, args.seed
        with tqdm(total=n_traj, desc="free-space rope data", unit="traj") as bar:
            data = collect_rope_dynamics(
                n_traj, steps, seed=data_seed, step_limit_m=args.step_limit,
                progress=lambda done, total: bar.update(1),
            )
        X, u, X_next, episode = data.X, data.u, data.X_next, data.episode
        if args.save_data is not None:
            args.save_data.parent.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(args.save_data, X=X, u=u, X_next=X_next, episode=episode,
                                traj=n_traj, steps=steps, seed=data_seed,
                                step_limit=args.step_limit)
    t_data = time.time() - t0
    # drop whole trajectories in which the simulation went unstable (MuJoCo resets a diverging
    # state and warns): non-finite values or a link jumping more than 10 cm in one 0.1 s step
    jump = np.abs(X_next - X)[:, : 3 * N_LINKS].reshape(len(X), N_LINKS, 3)
    bad_rows = (~np.isfinite(X).all(1) | ~np.isfinite(X_next).all(1)
                | (np.linalg.norm(jump, axis=-1).max(1) > 0.1))
    bad_eps = np.unique(episode[bad_rows])
    keep_rows = ~np.isin(episode, bad_eps)
    X, u, X_next, episode = X[keep_rows], u[keep_rows], X_next[keep_rows], episode[keep_rows]
    print(f"dropped {len(bad_eps)} unstable trajectories ({int((~keep_rows).sum())} rows)")

    train_cfg = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, seed=args.seed)
    xr, yr = relative_targets(torch.from_numpy(X).float(), torch.from_numpy(X_next).float())
    with tqdm(total=train_cfg.epochs, desc="training", unit="epoch") as bar:
        def progress(epoch: int, loss: float) -> None:
            bar.update(1)
            bar.set_postfix(loss=f"{loss:.4g}")

        mlp, result = train_mlp(xr, torch.from_numpy(u).float(), yr, ROPE_MLP_CONFIG, train_cfg,
                                progress=progress)
    t_train = time.time() - t0 - t_data
    model = RopeDynamics(mlp).eval()

    n_val = result.n_val
    val = slice(len(X) - n_val, len(X))
    with torch.no_grad():
        pred = model(torch.from_numpy(X[val]).float(), torch.from_numpy(u[val]).float()).numpy()
    d1 = np.linalg.norm((pred - X_next[val])[:, : 3 * N_LINKS].reshape(-1, N_LINKS, 3), axis=-1)
    still = np.linalg.norm((X[val] - X_next[val])[:, : 3 * N_LINKS].reshape(-1, N_LINKS, 3), axis=-1)
    # open loop on the held-out trajectories only (whole episodes at the end of the data)
    ep_val = episode[val]
    first_val = int(np.nonzero(episode == ep_val[0])[0][0]) if n_val else len(X)
    keep = episode >= episode[first_val] if n_val else np.zeros(len(X), bool)
    if n_val and first_val < len(X) - n_val:  # the validation split starts mid-episode: skip it
        keep &= episode > episode[first_val]
    ol = {h: open_loop_error(model, X[keep], u[keep], episode[keep], h) for h in (5, 25)}

    from importlib.metadata import version

    import online_gpis

    record = {
        "command": "python " + shlex.join([sys.argv[0], *cli_args]),
        "seed": args.seed,
        "data": {"trajectories": n_traj, "steps": steps, "seed": data_seed, "rows": int(len(X)),
                 "step_limit_m": args.step_limit, "dropped_unstable_trajectories": int(len(bad_eps)),
                 "n_train": result.n_train, "n_val": n_val},
        "model": {"hidden": list(ROPE_MLP_CONFIG.hidden), "frame": "links' centroid"},
        "train": {"lr": train_cfg.lr, "epochs": train_cfg.epochs,
                  "batch_size": train_cfg.batch_size, "val_fraction": train_cfg.val_fraction},
        "final_train_loss_scaled": result.train_loss[-1],
        "val_loss_scaled": result.val_loss,
        "one_step_link_error_m": {"mean": float(d1.mean()), "max": float(d1.max()),
                                  "mean_link_motion": float(still.mean())},
        "open_loop_link_error_m": {str(h): v for h, v in ol.items()},
        "seconds": {"data": round(t_data, 1), "train": round(t_train, 1)},
        "versions": {"online_gpis": online_gpis.__version__, "torch": torch.__version__,
                     "numpy": np.__version__, "mujoco": version("mujoco"),
                     "python": platform.python_version()},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    mlp.save(args.out, metadata={"seed": args.seed, "rows": int(len(X))})
    with args.out.with_suffix(".json").open("w") as f:
        json.dump(record, f, indent=2)
    print(json.dumps({k: record[k] for k in ("data", "one_step_link_error_m", "open_loop_link_error_m")},
                     indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
