"""An episode as a Rerun recording (``--set record=rerun``): ``episode.rrd`` in the run folder.

One time line, ``step`` (control steps; 0 is the reset), and these entities::

    world/true_obstacles     Boxes3D, static: the task's true obstacles H (bare boxes)
    world/goals              Points3D, static
    world/scene_cloud        Points3D, static: the camera's point cloud P (tasks with a camera)
    world/state/true         Points3D (+ world/state/true_line): the true state's components
    world/state/estimate     Points3D (+ _line): the controller's estimate (the tracker's)
    world/tools              Points3D: the robot's tools (states that carry them: the rope)
    world/gpis/training      Points3D coloured by label (-1 red, 0 yellow, +1 green)
    world/gpis/obstacles     Arrows3D: the obstacle points O with the GPIS gradient (unit, 3 cm)
    world/gpis/surface       Mesh3D: marching cubes of mu + Z sigma (the ablation: mu) at 0 on
                             the task's grid, every ``recording.mesh_every_k`` steps and the end
    world/mppi/rollouts      LineStrips3D: the lowest-cost sampled rollouts (goal component)
    world/mppi/plan          LineStrips3D: the nominal plan U rolled out by the nominal model
    camera/depth             DepthImage, camera/segmentation SegmentationImage (the rope)
    scalars/<column>         Scalars: cost terms, timings, GPIS size, distance, surface numbers

Everything is read from the env, the controller and its GPIS after the step (no state is
changed: a recorded run has the same steps as an unrecorded one). Needs the ``viz`` extra
(``rerun-sdk``, ``scikit-image``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from online_gpis.config import ConfigError, check
from online_gpis.experiments.surface import SurfaceSettings, knows_obstacles, task_truth
from online_gpis.gpis.recovery import flat_numbers, grid_fields, grid_points
from online_gpis.tasks.base import TaskBinding

#: the steps.csv columns logged as scalar series (and every timing, ``*_s``)
_SCALAR_PREFIXES = ("cost_", "surface_", "gpis_size", "distance", "n_obstacles")
VIZ_HINT = "record=rerun needs the viz extra: pip install 'online-gpis[viz]' (rerun-sdk, scikit-image)"


def import_rerun() -> Any:
    """The ``rerun`` module, or ConfigError with the install line."""
    try:
        import rerun as rr
        import skimage.measure  # noqa: F401 - marching cubes
    except ImportError as e:
        raise ConfigError(f"{VIZ_HINT} ({e})") from None
    return rr


def label_colours(labels: np.ndarray) -> np.ndarray:
    """(N,) labels in [-1, 1] -> (N, 3) uint8: -1 red, 0 yellow, +1 green."""
    t = np.clip((np.asarray(labels, dtype=np.float64) + 1) / 2, 0, 1)[:, None]  # (N, 1)
    red, yellow, green = np.array([220, 40, 40]), np.array([240, 200, 40]), np.array([40, 180, 70])
    lo = red + (yellow - red) * np.clip(2 * t, 0, 1)
    return np.where(t < 0.5, lo, yellow + (green - yellow) * np.clip(2 * t - 1, 0, 1)).astype(np.uint8)


def surface_mesh(
    field: np.ndarray, shape: tuple[int, ...], lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """Marching cubes of ``field`` (M,) (a grid of :func:`grid_points`, C order) at 0, the region
    ``field <= 0`` inside: vertices (V, 3) in the world and triangles (F, 3); ``None`` if empty.
    A one-layer grid (a planar task) is extruded to a prism about 1 cm thick."""
    from skimage.measure import marching_cubes

    vol = np.asarray(field, dtype=np.float64).reshape(shape)  # (nx, ny, nz)
    cell = np.array([(hi[i] - lo[i]) / shape[i] if shape[i] > 1 else 0.01 for i in range(3)])
    origin = np.array([lo[i] + cell[i] / 2 if shape[i] > 1 else lo[i] for i in range(3)])
    vol = np.where(np.isfinite(vol), vol, 1.0)
    flat = [i for i in range(3) if shape[i] == 1]
    for i in flat:  # two layers of the field between free layers: the prism's caps
        vol = np.concatenate([vol, vol], axis=i)
        origin[i] -= cell[i] / 2
    vol = np.pad(vol, 1, constant_values=1.0)  # closed at the grid's faces
    origin = origin - cell
    if vol.min() > 0 or vol.max() <= 0:
        return None
    verts, faces, _, _ = marching_cubes(-vol, level=0.0, spacing=tuple(cell))
    return verts + origin, faces.astype(np.uint32)


@dataclass(frozen=True)
class RecordingConfig:
    """Settings of ``record=rerun`` (``--set recording.<field>=...``).

    Attributes:
        mesh_every_k: the learned surface's mesh (marching cubes of mu + Z sigma, or of mu for
            the ablation, at 0) every k control steps (and at the end).
        mesh_resolution_m: its grid spacing (m); 0: the surface metric's (the task's).
        rollouts: how many of MPPI's sampled rollouts to log per step (the lowest-cost ones).
        images: log the camera's depth and segmentation images (tasks with a camera).
    """

    mesh_every_k: int = 5
    mesh_resolution_m: float = 0.0
    rollouts: int = 32
    images: bool = True

    def __post_init__(self) -> None:
        check(self.mesh_every_k >= 1, f"recording.mesh_every_k must be >= 1, got {self.mesh_every_k}")
        check(self.mesh_resolution_m >= 0, "recording.mesh_resolution_m must be >= 0")
        check(self.rollouts >= 0, f"recording.rollouts must be >= 0, got {self.rollouts}")


class RecordingSettings(SurfaceSettings, Protocol):
    """The run settings the recording reads (fields of ``RunConfig``)."""

    @property
    def method(self) -> str: ...

    @property
    def seed(self) -> int: ...

    @property
    def record(self) -> str: ...

    @property
    def recording(self) -> RecordingConfig: ...


class RerunRecorder:
    """Writes one episode to ``path`` (see the module doc). Built before the run folder exists
    (checks the extra); the file is opened at the first logged step."""

    def __init__(self, cfg: RecordingSettings, binding: TaskBinding, ctrl: Any, path: Path) -> None:
        self.rr = import_rerun()
        self.cfg, self.binding, self.ctrl, self.path = cfg, binding, ctrl, Path(path)
        self.rec: Any = None
        self.truth = None
        self._grid: tuple[np.ndarray, tuple[int, ...]] | None = None

    # ------------------------------------------------------------------ helpers

    def _open(self, state: np.ndarray) -> None:
        rr = self.rr
        name = f"{self.cfg.task}-{self.cfg.method}-s{self.cfg.seed}"
        self.rec = rr.RecordingStream("online-gpis", recording_id=name)
        self.rec.save(str(self.path))
        rec = self.rec
        b = self.binding
        if knows_obstacles(self.cfg.task):
            self.truth = task_truth(self.cfg.task, b, state[None], np.zeros(0, dtype=bool))
            quats = np.array([_quat(r) for r in self.truth.rotations]).reshape(-1, 4)
            rec.log("world/true_obstacles", rr.Boxes3D(
                centers=self.truth.centres, half_sizes=self.truth.halves, quaternions=quats,
                colors=(90, 90, 100), labels=list(self.truth.names) or None), static=True)
        rec.log("world/goals", rr.Points3D(b.goals().numpy(), colors=(40, 200, 60), radii=0.01),
                static=True)
        if b.scene_cloud is not None:
            rec.log("world/scene_cloud", rr.Points3D(np.asarray(b.scene_cloud), colors=(150, 150, 160),
                                                     radii=0.002), static=True)

    def _components(self, x: np.ndarray) -> np.ndarray:
        """(nx,) -> (n, 3) the GPIS's points of a state."""
        with torch.no_grad():
            return self.binding.components(torch.as_tensor(x, dtype=torch.float64)).reshape(-1, 3).numpy()

    def _log_state(self, entity: str, x: np.ndarray, colour: tuple[int, int, int]) -> None:
        rr, rec = self.rr, self.rec
        comp = self._components(x)
        rec.log(entity, rr.Points3D(comp, colors=colour, radii=0.008))
        if len(comp) > 1:
            rec.log(f"{entity}_line", rr.LineStrips3D([comp], colors=colour, radii=0.003))

    def _log_gpis(self, t: int, final: bool) -> None:
        rr, rec = self.rr, self.rec
        gpis = getattr(self.ctrl, "gpis", None)
        if gpis is None or len(gpis) == 0:
            return
        use_unc = bool(self.cfg.cost.use_uncertainty)
        pts, lab = gpis.data.points.cpu().numpy(), gpis.data.labels.cpu().numpy()
        rec.log("world/gpis/training", rr.Points3D(pts, colors=label_colours(lab), radii=0.004))
        o, og = gpis.obstacle_set(use_uncertainty=use_unc)  # cached per update: the controller's O
        o, og = o.cpu().numpy(), og.cpu().numpy()
        g = og / np.maximum(np.linalg.norm(og, axis=1, keepdims=True), 1e-12)
        rec.log("world/gpis/obstacles", rr.Arrows3D(origins=o, vectors=0.03 * g, colors=(232, 67, 147)))
        if self.truth is not None and (final or t % self.cfg.recording.mesh_every_k == 0):
            if self._grid is None:
                res = self.cfg.recording.mesh_resolution_m or self.cfg.surface.resolution_m
                self._grid = grid_points(self.truth.lo, self.truth.hi, res or self.truth.resolution_m)
            grid, shape = self._grid
            upper, mean = grid_fields(gpis, grid)
            mesh = surface_mesh(upper if use_unc else mean, shape, self.truth.lo, self.truth.hi)
            if mesh is None:
                rec.log("world/gpis/surface", rr.Clear(recursive=False))
            else:
                rec.log("world/gpis/surface", rr.Mesh3D(vertex_positions=mesh[0], triangle_indices=mesh[1],
                                                        albedo_factor=(155, 89, 182, 200)))

    def _log_mppi(self, estimate: np.ndarray) -> None:
        rr, rec = self.rr, self.rec
        get = getattr(self.ctrl, "last_rollouts", None)
        roll = get() if get is not None else None
        if roll is None:
            return
        states, cost, u_plan = roll
        gi = int(self.binding.goal_idx.reshape(-1)[0])
        k = min(self.cfg.recording.rollouts, states.shape[0])
        if k > 0:
            best = torch.argsort(cost)[:k]
            with torch.no_grad():
                comp = self.binding.components(states[best].double())  # (k, T, n, 3)
            x0 = self._components(estimate)[gi]
            paths = np.concatenate([np.broadcast_to(x0, (k, 1, 3)), comp[:, :, gi].numpy()], axis=1)
            rec.log("world/mppi/rollouts", rr.LineStrips3D(list(paths), colors=(120, 160, 220), radii=0.001))
        x = torch.as_tensor(estimate, dtype=self.ctrl.dtype, device=self.ctrl.device).unsqueeze(0)
        path = [x]
        with torch.no_grad():
            for u in u_plan:  # the nominal plan through the nominal model (pure: no state)
                path.append(self.ctrl.f(path[-1], u.unsqueeze(0)))
            comp = self.binding.components(torch.cat(path).double())[:, gi].cpu().numpy()  # (T + 1, 3)
        rec.log("world/mppi/plan", rr.LineStrips3D([comp], colors=(255, 140, 0), radii=0.003))

    def _log_scalars(self, row: dict[str, Any]) -> None:
        rr, rec = self.rr, self.rec
        for key, v in row.items():
            if key == "t" or isinstance(v, bool | str) or not np.isscalar(v):
                continue
            wanted = key.startswith(_SCALAR_PREFIXES) or key.endswith("_s")
            if wanted and np.isfinite(v):
                rec.log(f"scalars/{key}", rr.Scalars(float(v)))

    # ------------------------------------------------------------------ the contract

    def log_step(
        self, t: int, state: np.ndarray, estimate: np.ndarray, frame: Any, row: dict[str, Any]
    ) -> None:
        """Log step ``t``: after the env's step ``t`` and the controller's plan from ``estimate``."""
        rr = self.rr
        if self.rec is None:
            self._open(np.asarray(state, dtype=np.float64))
        rec = self.rec
        rec.set_time("step", sequence=int(t))
        self._log_state("world/state/true", state, (31, 119, 180))
        self._log_state("world/state/estimate", estimate, (255, 127, 14))
        n3 = 3 * self._components(state).shape[0]
        if len(state) > n3 and (len(state) - n3) % 3 == 0:  # the state carries the tools' positions
            rec.log("world/tools", rr.Points3D(np.asarray(state[n3:]).reshape(-1, 3), colors=(60, 60, 60),
                                               radii=0.02))
        if frame is not None and self.cfg.recording.images:
            d = np.asarray(frame.depth)
            # (H, W) in millimetres, 0: nothing seen (half the size of float32 metres)
            mm = np.where(np.isfinite(d) & (d > 0), np.round(d * 1000.0), 0)
            depth = mm.clip(0, 65535).astype(np.uint16)
            rec.log("camera/depth", rr.DepthImage(depth, meter=1000.0))
            rec.log("camera/segmentation", rr.SegmentationImage(np.asarray(frame.mask, dtype=np.uint8)))
        self._log_gpis(t, final=False)
        self._log_mppi(np.asarray(estimate, dtype=np.float64))
        self._log_scalars(row)

    def finish(self, surface: dict[str, Any] | None) -> Path:
        """The final surface mesh and the end-of-episode surface numbers; closes the file."""
        rr = self.rr
        if self.rec is None:
            return self.path
        self._log_gpis(-1, final=True)
        if surface is not None:
            for key, v in flat_numbers(surface).items():
                if np.isfinite(v):
                    self.rec.log(f"scalars/final_{key}", rr.Scalars(v))
        self.rec.flush()
        self.rec.disconnect()
        return self.path


def _quat(rot: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> (4,) quaternion (x, y, z, w), Rerun's order."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(rot).as_quat()


def view(run: Path) -> int:
    """Open ``run``'s ``episode.rrd`` (a run folder or the file) in the Rerun viewer where one is
    installed (the ``rerun`` command of rerun-sdk); otherwise print how. Returns an exit code."""
    import shutil
    import subprocess

    path = run / "episode.rrd" if run.is_dir() else run
    if not path.is_file():
        print(f"online-gpis view: no recording at {path} (record one with --set record=rerun)")
        return 1
    import os
    import sys

    beside = Path(sys.executable).with_name("rerun")  # the venv's, when it is not on PATH
    exe = shutil.which("rerun") or (str(beside) if beside.is_file() else None)
    if exe is None:
        print(f"no Rerun viewer here: pip install 'online-gpis[viz]', then `rerun {path}` "
              f"(or open the file in the viewer of any machine with rerun-sdk {_sdk_version()})")
        return 1
    headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if sys.platform.startswith("linux") and headless:
        print(f"no display here: copy {path} to a machine with one and run `rerun {path.name}`, or "
              f"serve it to a browser with `{exe} --web-viewer {path}`")
        return 1
    print(f"opening {path} in the Rerun viewer ({exe})")
    return subprocess.call([exe, str(path)])


def _sdk_version() -> str:
    try:
        from importlib.metadata import version

        return ">= " + version("rerun-sdk")
    except Exception:  # noqa: BLE001 - a hint only
        return ">= 0.22"
