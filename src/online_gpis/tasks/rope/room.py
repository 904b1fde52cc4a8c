"""The rope task's room: the binding to the MuJoCo env, its error statistics, its figures.

Its settings (Table II's rope column, the baselines' tuning) are :mod:`online_gpis.settings`'s.

* binding: the learned rope MLP (``dynamics/rope.py``), the 25 link centres as the GPIS's
  components, the centre link (12) as the goal component, the camera with D and P;
* figures: a Fig. 3-style camera view (the scene at the start, the barrier, the rope centre's
  path) and a Fig. 4-style picture of the learned GPIS (voxels where mu + Z sigma <= 0, three
  views, gradient arrows at the obstacle points).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from online_gpis.config import ConfigError, from_dict
from online_gpis.perception import Frame
from online_gpis.tasks.base import EpisodeRecord, TaskBinding, TaskSettings
from online_gpis.tasks.rope.config import RopeConfig

#: per estimator, how much larger the rope MLP's free-space one-step error on the links reads
#: through it than on the simulator's state (scripts/calibrate_tampc_tracked.py writes it)
TRACKED_ERROR_FILE = Path(__file__).resolve().parents[2] / "dynamics" / "weights" / "rope_tracked_error.json"


def error_scale(model: Any, estimator: str, nx: int, n_links: int, tool_error: float) -> torch.Tensor:
    """TAMPC's E (nx,) for the rope as the controller sees it: the MLP's mean absolute one-step
    error on the links (its training split), times the calibrated ratio of the run's estimator
    (:data:`TRACKED_ERROR_FILE`; 1 on the true state), and the tools' IK tracking error.

    Raises:
        ConfigError: a tracked run whose estimator has no calibration.
    """
    import json

    e = model.mean_abs_error.detach().to("cpu", torch.float64).clone()
    e[3 * n_links :] = tool_error
    if estimator != "true":
        table = json.loads(TRACKED_ERROR_FILE.read_text()) if TRACKED_ERROR_FILE.is_file() else {}
        if estimator not in table:
            raise ConfigError(
                f"TAMPC on the rope has no error calibration for estimator {estimator!r}; run "
                f"scripts/calibrate_tampc_tracked.py <results> --estimator {estimator}"
            )
        e[: 3 * n_links] *= float(table[estimator]["link_error_ratio"])
    if e.shape != (nx,) or not bool((e > 0).all()):
        raise ValueError(f"rope error scale must be ({nx},) and > 0")
    return e


def rope_config(cfg: TaskSettings) -> RopeConfig:
    """The env config of a run: ``cfg.env`` (validated) with the run's step budget."""
    return from_dict(RopeConfig, {**dict(cfg.env), "max_steps": cfg.max_steps}, _prefix="env.")


def validate(cfg: TaskSettings) -> None:
    """Check the run's env options (``--set env.<key>=...``) without building the scene."""
    rope_config(cfg)


def bind(cfg: TaskSettings) -> TaskBinding:
    """The MuJoCo rope env and the shipped rope MLP."""
    from online_gpis.dynamics.rope import link_components, load_rope_dynamics
    from online_gpis.tasks.rope.env import RopeEnv

    rc = rope_config(cfg)
    model = load_rope_dynamics(device=cfg.device, dtype=cfg.mppi.torch_dtype)
    env = RopeEnv(rc)

    def render(e: RopeEnv) -> Frame | None:
        return e.camera_frame()  # None: this step's frame was lost (env.frame_drop_p)

    def proprioception(e: RopeEnv, info: dict[str, Any]) -> dict[str, np.ndarray]:
        return {"tools": info["grippers"]}  # (2, 3): the robot knows its tool centre points

    def applied_action(info: dict[str, Any]) -> np.ndarray:
        # the commanded motion after the kinematic limits, not the measured tool motion: a tool
        # that stalls against the caught rope is the obstacle evidence eq. 2 must keep
        return np.asarray(info["u_applied"], dtype=np.float64)

    def snapshot(e: RopeEnv) -> np.ndarray:
        return np.concatenate([e.render_rgb("fixed", 320, 240), e.render_rgb("side", 320, 240)], 1)

    return TaskBinding(
        env, model.predict, link_components, torch.tensor([rc.centre_link]), nx=env.nx, nu=env.nu,
        camera=env.camera, scene_depth=env.scene_depth, scene_cloud=env.scene_cloud, render=render,
        proprioception=proprioception, object_model=rc,
        voxel_bounds=(tuple(rc.cloud_low), tuple(rc.cloud_high)), snapshot=snapshot,
        error_scale=(
            error_scale(model, cfg.estimator, env.nx, rc.n_links, cfg.tampc.default_error_scale)
            if cfg.method == "tampc" else None
        ),
        applied_action=applied_action,
    )


# ----------------------------------------------------------------------------- figures


def _links(states: np.ndarray, n: int) -> np.ndarray:
    """(T, nx) -> (T, n, 3)."""
    return np.asarray(states)[:, : 3 * n].reshape(len(states), n, 3)


def plot_camera_view(path: Path, record: EpisodeRecord) -> Path:
    """Fig. 3: the fixed camera's view of the start (robot, rope, hook, barrier, goal), with the
    rope centre's path (true and estimated) projected into the image."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = record.binding.env
    cfg = env.config
    env.reset(seed=record.cfg.seed)
    w, h = 640, 480
    img = env.render_rgb("fixed", w, h)
    side = env.render_rgb("side", w, h)
    cam = env.camera
    sx, sy = w / cam.width, h / cam.height
    links = _links(record.states, cfg.n_links)
    ests = _links(record.estimates, cfg.n_links)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    ax = axes[0]
    ax.imshow(img)
    for pts, style, label in ((links[:, cfg.centre_link], "-", "rope centre (true)"),
                              (ests[:, cfg.centre_link], "--", "rope centre (estimate)")):
        u, v, z = cam.project(pts)
        ok = z > 0
        ax.plot(u[ok] * sx, v[ok] * sy, style, color="#1f77b4" if style == "-" else "#ff7f0e",
                lw=1.5, label=label)
    u, v, _ = cam.project(links[-1])
    ax.plot(u * sx, v * sy, ".", color="#d62728", ms=4, label="rope at the end")
    u, v, _ = cam.project(np.asarray(cfg.goal)[None])
    ax.plot(u * sx, v * sy, "x", color="#2ca02c", ms=10, mew=2, label="goal")
    ax.set_title("a) fixed camera: the barrier hides the hook's top", fontsize=9)
    ax.legend(loc="lower right", fontsize=7)
    ax.axis("off")
    axes[1].imshow(side)
    axes[1].set_title("b) side view at the start", fontsize=9)
    axes[1].axis("off")
    fig.suptitle(record.title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_gpis_voxels(path: Path, record: EpisodeRecord, voxel_m: float = 0.025) -> Path:
    """Fig. 4: the learned GPIS voxelised (mu + Z sigma <= 0, or mu <= 0 for the ablation) from
    three views, the true hook outlined, gradient arrows at the obstacle points O. The floor
    (z < 5 cm) is not drawn, as in the paper."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gpis = record.gpis
    cfg = record.binding.env.config
    use_unc = record.cfg.cost.use_uncertainty
    lo = np.array([0.35, -0.55, 0.05])
    hi = np.array([1.0, 0.55, 1.25])
    axes_pts = [np.arange(lo[i], hi[i], voxel_m) + voxel_m / 2 for i in range(3)]
    grid = np.stack(np.meshgrid(*axes_pts, indexing="ij"), -1).reshape(-1, 3)
    post = gpis.posterior(torch.as_tensor(grid), var="screen" if use_unc else "none")
    field = (post.upper if use_unc else post.mean).numpy()
    occ = grid[field <= 0]
    o, og = gpis.obstacle_set(use_uncertainty=use_unc)
    o, og = o.numpy(), og.numpy()
    o_sel = o[:, 2] >= lo[2] if len(o) else np.zeros(0, bool)
    o, og = o[o_sel], og[o_sel]
    gdir = og / np.maximum(np.linalg.norm(og, axis=1, keepdims=True), 1e-12)
    boxes = [(np.array(p), np.array(hh)) for _, p, hh in cfg.hook_boxes()]
    fig = plt.figure(figsize=(14, 4.8))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    if len(occ):
        ax3.scatter(occ[:, 0], occ[:, 1], occ[:, 2], c=occ[:, 2], cmap="viridis", marker="s", s=6,
                    alpha=0.6)
    if len(o):
        ax3.quiver(o[:, 0], o[:, 1], o[:, 2], gdir[:, 0], gdir[:, 1], gdir[:, 2], length=0.05,
                   color="#e84393", linewidth=0.6)
    ax3.set_xlim(lo[0], hi[0])
    ax3.set_ylim(lo[1], hi[1])
    ax3.set_zlim(lo[2], hi[2])
    ax3.set_xlabel("x")
    ax3.set_ylabel("y")
    ax3.set_zlabel("z")
    ax3.set_title("perspective", fontsize=9)
    from matplotlib.patches import Rectangle

    for k, (a, b, name) in enumerate(((0, 2, "front (x-z)"), (1, 2, "side (y-z)")), start=2):
        ax = fig.add_subplot(1, 3, k)
        if len(occ):
            ax.scatter(occ[:, a], occ[:, b], c="#9b59b6", marker="s", s=8, alpha=0.25, lw=0,
                       label=f"learned obstacle ({len(occ)} voxels)")
        if len(o):
            ax.quiver(o[:, a], o[:, b], gdir[:, a], gdir[:, b], color="#e84393", scale=30, width=0.003,
                      label=f"obstacle points |O|={len(o)}")
        for c, hh in boxes:
            ax.add_patch(Rectangle((c[a] - hh[a], c[b] - hh[b]), 2 * hh[a], 2 * hh[b], fill=False,
                                   ec="k", lw=1.2))
        links = _links(record.states, cfg.n_links)
        ax.plot(links[:, cfg.centre_link, a], links[:, cfg.centre_link, b], "-", color="#1f77b4",
                lw=1, label="rope centre path")
        ax.plot(links[-1, :, a], links[-1, :, b], ".-", color="#d62728", ms=3, lw=0.8,
                label="rope at the end")
        ax.add_patch(plt.Circle((cfg.goal[a], cfg.goal[b]), cfg.goal_radius_m, fill=False,
                                ec="#2ca02c", lw=1.5))
        ax.set_xlim(lo[a], hi[a])
        ax.set_ylim(lo[b], hi[b])
        ax.set_aspect("equal")
        ax.set_title(name + " (hook outlined)", fontsize=9)
        if k == 2:
            ax.legend(loc="lower left", fontsize=6)
    fig.suptitle(f"learned GPIS, {'mu + Z sigma' if use_unc else 'mu'} <= 0 - {record.title}",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_episode(path: Path, record: EpisodeRecord) -> list[Path]:
    """The rope's figures: ``path`` (Fig. 3 camera view) and, beside it, ``gpis.png`` (Fig. 4; named
    ``<stem>_gpis.png`` when ``path`` is not a run folder's ``figure.png``)."""
    path = Path(path)
    out = [plot_camera_view(path, record)]
    if record.gpis is not None:
        name = "gpis.png" if path.name == "figure.png" else f"{path.stem}_gpis.png"
        out.append(plot_gpis_voxels(path.with_name(name), record))
    return out


# ----------------------------------------------------------------------------- surface recovery

#: the surface-recovery grid: Fig. 4's box (floor below z = 5 cm excluded), 2 cm apart
SURFACE_BOX = ((0.35, -0.55, 0.05), (1.0, 0.55, 1.25))


def true_obstacles(binding: TaskBinding, states: np.ndarray, contacts: np.ndarray) -> Any:
    """The hook as H for the surface-recovery metric (``experiments/surface.py``).

    The boxes are read from the compiled MuJoCo model: every colliding box geom named ``hook/...``
    (so a changed or extended hook is followed), posed by the simulator; grown by the rope's
    radius (the GPIS's points are link centres). A surface sample (on the grown boxes) is *seen*
    when it lies within that radius + 1 cm of the camera's cloud P (the part in view; the barrier
    hides the arm's top and the tip)."""
    import mujoco
    from scipy.spatial import cKDTree

    from online_gpis.gpis.recovery import TrueObstacles

    env = binding.env
    m, d = env.model, env.data  # poses as the simulator has them (the env has been reset)
    from online_gpis.tasks.rope.scene import hook_geom_names

    ids = [g for g in (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in hook_geom_names(m))
           if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
    tree = cKDTree(np.asarray(binding.scene_cloud, dtype=np.float64))
    r = env.config.rope_radius_m
    return TrueObstacles.from_boxes(
        d.geom_xpos[ids].copy(), m.geom_size[ids].copy(), *map(np.array, SURFACE_BOX),
        rotations=d.geom_xmat[ids].reshape(-1, 3, 3).copy(), clearance_m=r,
        resolution_m=0.02, seen=lambda p: tree.query(p, k=1)[0] <= r + 0.01,
        seen_means="within the rope's radius + 1 cm of the camera's point cloud P",
        names=tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in ids),
    )
