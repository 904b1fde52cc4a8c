"""``RopeEnv``: a 16-dof two-armed robot lifts a rope out from under a hook (paper IV.B).

State ``X`` (81,): the 25 rope link centres (link 0 first, xyz flattened, 75) then the left and
right tool positions (6), m. Action ``u = [dp_left, dp_right]`` (6,): tool displacements (m), each
component clipped to ``step_limit_m``. A control step adds ``u`` to the commanded tool positions,
clips them into the workspace box (and the tool separation below the rope length), solves the
two-tool IK from the previous joint targets, and interpolates the joint targets over the
``substeps`` physics steps. Success (``terminated``): the centre link within ``goal_radius_m`` of
the goal; ``truncated`` at ``max_steps``.

>>> env = RopeEnv()
>>> obs, info = env.reset(seed=0)
>>> obs, reward, terminated, truncated, info = env.step(np.zeros(6))
>>> frame = env.render_frame()          # depth (H, W), rope mask (H, W), camera
>>> frame = env.camera_frame()          # the same, or None when the step's frame was lost
>>> env.close()

The perturbations of ``RopeConfig`` (link mass, joint stiffness and damping, hook friction,
depth noise, lost frames; all off by default) change this world only: the scene's physics, and
the camera's frames through :mod:`~online_gpis.tasks.rope.depth_noise`. Their random draws
come from a sensor generator seeded at reset from the env's ``np_random`` (after the start's
jitter), and only when a sensor perturbation is on, so an unperturbed env draws what it always did.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from online_gpis.config import apply_overrides
from online_gpis.perception import Frame, look_at_camera
from online_gpis.sim_checks import raise_mujoco_warnings
from online_gpis.tasks.rope import scene
from online_gpis.tasks.rope.config import RopeConfig
from online_gpis.tasks.rope.depth_noise import apply_depth_noise
from online_gpis.tasks.rope.robot import (
    SIDES,
    DualArmIK,
    add_robot,
    joint_names,
    robot_geom_ids,
    tool_body,
    tool_site,
)

NU = 6  # action: left then right tool displacement (m)


def state_size(n_links: int) -> int:
    """Size of the state vector: link centres then the two tool positions."""
    return 3 * n_links + 6


def build_model(cfg: RopeConfig) -> mujoco.MjModel:
    """Compile the task scene: environment, robot and the rope held by both tools."""
    spec = scene.new_spec(cfg, "rope")
    scene.add_environment(spec, cfg)
    add_robot(spec, cfg.robot)
    scene.add_rope(spec, cfg, np.array([cfg.start_x_m, cfg.start_half_span_m, cfg.start_z_m]))
    scene.add_tool_welds(spec, cfg, tool_body("left"), tool_body("right"))
    return spec.compile()


class RopeEnv(gym.Env):
    """The rope-under-a-hook task as a Gymnasium env (MuJoCo, rendering offscreen on demand).

    Args:
        config: task numbers; ``None`` uses :class:`RopeConfig`'s defaults.

    Spaces:
        observation: ``Box(-inf, inf, (81,), float64)``, the state ``X``.
        action: ``Box(-step_limit_m, step_limit_m, (6,), float64)``; actions outside are clipped
            (``info["u_clipped"]``). ``info["u_applied"]`` (6,) is the tool displacement the
            step's joint targets command after that bound, the workspace box and the IK.

    Attributes:
        goal: (3,) goal centre (m); ``goal_radius``: its radius (m).
        camera: the fixed camera; ``scene_depth`` (H, W) and ``scene_cloud`` (P, 3) are its view
            of the environment without robot and rope (the barrier included), computed on first use.
        nx, nu, n_links, centre_link: 81, 6, 25, 12.
    """

    metadata = {"render_modes": []}

    def __init__(self, config: RopeConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = RopeConfig() if config is None else config
        self.model = build_model(cfg)
        self.data = mujoco.MjData(self.model)
        self.n_links = cfg.n_links
        self.centre_link = cfg.centre_link
        self.nx = state_size(cfg.n_links)
        self.nu = NU
        self.goal = np.array(cfg.goal, dtype=np.float64)
        self.goal_radius = cfg.goal_radius_m
        lim = cfg.step_limit_m
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self.nx,), dtype=np.float64)
        self.action_space = spaces.Box(-lim, lim, shape=(NU,), dtype=np.float64)
        # the pinhole model of the scene's fixed camera (MuJoCo's cameras look along their -z
        # with +y up in the image; the pinhole convention looks along +z with v down; MuJoCo's
        # depth renders hold the distance along the optical axis, the pinhole z)
        self.camera = look_at_camera(np.array(cfg.camera_pos), np.array(cfg.camera_target),
                                     cfg.camera_fovy_deg, cfg.image_width, cfg.image_height)
        # ids, resolved once
        m = self.model
        self.ids = scene.RopeIds.from_model(m, cfg.n_links)
        self._is_robot_geom = np.zeros(m.ngeom, dtype=bool)  # (ngeom,) lookup
        self._is_robot_geom[robot_geom_ids(m)] = True
        jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in joint_names()]
        self._robot_qadr = m.jnt_qposadr[jids].copy()  # (16,)
        self._robot_dadr = m.jnt_dofadr[jids].copy()  # (16,)
        self._tool_sites = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, tool_site(s))
                                     for s in SIDES])
        self._root_qadr = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "rope/free")]
        self._ws_low = np.array(cfg.workspace_low)
        self._ws_high = np.array(cfg.workspace_high)
        self.ik = DualArmIK(m, cfg.ik_iterations, cfg.ik_damping, cfg.ik_converged_m,
                            cfg.ik_orientation_weight, cfg.ik_posture_gain, cfg.ik_max_dq_rad)
        self.ik.home = self._home_posture()
        self._q_cmd = self.ik.home.copy()  # (16,) joint targets
        self._p_cmd = np.zeros((2, 3))  # commanded tool positions (m)
        self._steps = 0
        self._substep_contacts = (0, 0)  # (rope, robot): substeps of the last step touching the hook
        self._timing = {"ik_s": 0.0, "physics_s": 0.0}
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._scene_depth: np.ndarray | None = None
        self._scene_cloud: np.ndarray | None = None
        #: the camera's draws (noise, lost frames): seeded at reset when a sensor perturbation is on
        self._sensor_rng: np.random.Generator | None = None
        self._frame_lost = False

    # ------------------------------------------------------------------ set-up
    def _settled_targets(self, offsets: np.ndarray | None = None) -> np.ndarray:
        cfg = self.config
        s = cfg.settle_half_span_m
        p = np.array([[cfg.start_x_m, s, cfg.start_z_m], [cfg.start_x_m, -s, cfg.start_z_m]])
        return p if offsets is None else p + offsets

    def _home_posture(self) -> np.ndarray:
        """Joint positions with the tools at the settled start: arms bent, elbows up."""
        guess = np.zeros(16)
        for k in (2, 9):  # shoulder pitch up, elbow bent down, wrist level
            guess[k], guess[k + 3], guess[k + 5] = -0.3, 1.4, -0.5
        self.ik.posture_gain = 0.0
        res = self.ik.solve(guess, self._settled_targets(), iterations=500)
        self.ik.posture_gain = self.config.ik_posture_gain
        if res.error_m.max() > self.config.ik_tol_m:
            raise RuntimeError(f"the robot cannot reach the start (IK error {res.error_m} m)")
        return res.q

    # ------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Straight rope at the (jittered) start, tools moved in and held until it settles.

        ``options`` is not used (must be ``None`` or empty).
        """
        super().reset(seed=seed)
        if options:
            raise ValueError(f"RopeEnv.reset takes no options, got {sorted(options)}")
        cfg = self.config
        j = cfg.start_jitter_m
        line = self.np_random.uniform(-j, j, size=2)  # (dx, dz) of the start line
        offsets = self.np_random.uniform(-j, j, size=(2, 3))  # settled tool offsets
        shift = np.array([line[0], 0.0, line[1]])
        span = cfg.start_half_span_m
        start = np.array([[cfg.start_x_m, span, cfg.start_z_m],
                          [cfg.start_x_m, -span, cfg.start_z_m]]) + shift
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        res = self.ik.solve(self.ik.home, start, iterations=200)
        if res.error_m.max() > cfg.ik_tol_m:
            raise RuntimeError(f"the robot cannot reach the jittered start (IK error {res.error_m} m)")
        d.qpos[self._robot_qadr] = res.q
        d.ctrl[:] = res.q
        # the rope's left tip at the left tool, straight along -y: exactly as long as the span
        d.qpos[self._root_qadr:self._root_qadr + 3] = res.positions[0]
        d.qpos[self._root_qadr + 3:self._root_qadr + 7] = (1.0, 0.0, 0.0, 0.0)
        self._q_cmd = res.q.copy()
        self._p_cmd = res.positions.copy()
        mujoco.mj_forward(m, d)
        settled = self._settled_targets(offsets) + shift
        for k in range(1, cfg.approach_steps + 1):
            self._move(start + (settled - start) * k / cfg.approach_steps)
        for _ in range(cfg.hold_steps):
            self._move(self._p_cmd)
        self._steps = 0
        self._substep_contacts = (0, 0)
        self._frame_lost = False
        if cfg.sensor_perturbed:  # drawn after the jitter: the start is the unperturbed one
            self._sensor_rng = np.random.default_rng(int(self.np_random.integers(2**63)))
        obs = self._observe()
        return obs, self._info(obs, False, 0.0, False, False)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move the commanded tool positions by ``action`` (6,) m; see the module docstring."""
        u = np.asarray(action, dtype=np.float64).reshape(-1)
        if u.shape != (NU,) or not np.isfinite(u).all():
            raise ValueError(f"action must be 6 finite numbers, got {action!r}")
        lim = self.config.step_limit_m
        u_clipped = bool((np.abs(u) > lim).any())
        u = np.clip(u, -lim, lim)
        before = self._p_cmd.copy()
        ws_clipped, ik_err = self._move(self._p_cmd + u.reshape(2, 3))
        self._steps += 1
        # MuJoCo resets an unstable simulation itself; that step's state is void, say so
        raise_mujoco_warnings(self.model, self.data, step=self._steps)
        obs = self._observe()
        ik_clipped = ws_clipped or ik_err > self.config.ik_tol_m
        info = self._info(obs, u_clipped, ik_err, ik_clipped, ws_clipped)
        # the displacement the joint targets command after the step bound, the workspace and the
        # IK (6,): u itself unless a limit cut it (RunConfig.observe_action="applied")
        info["u_applied"] = (self._p_cmd - before).reshape(-1)
        if self.config.frame_drop_p > 0:  # this step's camera frame is lost (camera_frame: None)
            self._frame_lost = bool(self._sensor().random() < self.config.frame_drop_p)
            info["frame_dropped"] = self._frame_lost
        terminated = bool(info["success"])
        truncated = self._steps >= self.config.max_steps
        return obs, -info["distance"], terminated, truncated, info

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    # ------------------------------------------------------------------ control step
    def clip_to_workspace(self, targets: np.ndarray) -> tuple[np.ndarray, bool]:
        """Clip tool targets (2, 3) into the box and their separation below ``max_separation_m``."""
        p = np.clip(targets, self._ws_low, self._ws_high)
        clipped = not np.allclose(p, targets, rtol=0.0, atol=1e-12)
        gap = p[0] - p[1]
        dist = float(np.linalg.norm(gap))
        cap = self.config.max_separation_m
        if dist > cap:  # pull both towards their midpoint (stays inside the convex box)
            mid = p.mean(axis=0)
            p = np.stack([mid + gap * cap / (2 * dist), mid - gap * cap / (2 * dist)])
            clipped = True
        return p, clipped

    def _move(self, targets: np.ndarray) -> tuple[bool, float]:
        """Command tool positions (2, 3); return (workspace clipped, IK error m)."""
        wanted = np.asarray(targets, dtype=np.float64)
        p, ws_clipped = self.clip_to_workspace(wanted)
        t0 = time.perf_counter()
        res = self.ik.solve(self._q_cmd, p)
        ik_err = float(np.linalg.norm(res.positions - p, axis=1).max())
        t1 = time.perf_counter()
        q0, q1 = self._q_cmd, res.q
        m, d = self.model, self.data
        n = self.config.substeps
        rope_n = robot_n = 0
        for k in range(1, n + 1):
            d.ctrl[:] = q0 + (q1 - q0) * (k / n)
            mujoco.mj_step(m, d)
            rope_n += self.rope_hook_contact()
            robot_n += self.robot_hook_contact()
        # contact inside the step: a brush with the hook can begin and end between two step ends
        self._substep_contacts = (rope_n, robot_n)
        self._timing = {"ik_s": t1 - t0, "physics_s": time.perf_counter() - t1}
        self._q_cmd = q1
        # what the joint targets really command (equal to p within the IK tolerance)
        self._p_cmd = res.positions
        return ws_clipped, ik_err

    # ------------------------------------------------------------------ queries
    def link_positions(self) -> np.ndarray:
        """Rope link centres (n_links, 3), m."""
        return self.data.xipos[self.ids.link_bodies].copy()

    def tool_positions(self) -> np.ndarray:
        """Actual tool positions (2, 3) (left, right), m."""
        return self.data.site_xpos[self._tool_sites].copy()

    @property
    def commanded_tools(self) -> np.ndarray:
        """Commanded tool positions (2, 3), m: the forward kinematics of the joint targets."""
        return self._p_cmd.copy()

    @property
    def joint_targets(self) -> np.ndarray:
        """Joint targets (16,), rad."""
        return self._q_cmd.copy()

    def robot_qpos(self) -> np.ndarray:
        """Robot joint positions (16,), rad."""
        return self.data.qpos[self._robot_qadr].copy()

    @property
    def timings(self) -> dict[str, float]:
        """Wall-clock seconds of the last control step: ``ik_s`` (the IK solve) and ``physics_s``
        (the substeps). Kept out of ``info``, which holds only what the simulation decides (a
        seeded step gives the same info every time); the run loop records these as ``env_ik_s``
        and ``env_physics_s``."""
        return dict(self._timing)

    def rope_hook_contact(self) -> bool:
        """Whether any rope link touches the hook."""
        d = self.data
        if d.ncon == 0:
            return False
        g = d.contact.geom[: d.ncon]  # (ncon, 2)
        rope, hook = self.ids.is_rope_geom, self.ids.is_hook_geom
        return bool(((rope[g[:, 0]] & hook[g[:, 1]]) | (rope[g[:, 1]] & hook[g[:, 0]])).any())

    def robot_hook_contact(self) -> bool:
        """Whether any robot geom (an arm, a hand, a tool) touches the hook.

        The arms cannot pass through the hook (``RobotConfig.collide_with_hook``); one pressed
        against it stalls, its tool falls behind the command (``info["track_error_m"]``) and the
        rope stops following the plan's ``u`` without touching the hook itself.
        """
        d = self.data
        if d.ncon == 0:
            return False
        g = d.contact.geom[: d.ncon]  # (ncon, 2)
        robot, hook = self._is_robot_geom, self.ids.is_hook_geom
        return bool(((robot[g[:, 0]] & hook[g[:, 1]]) | (robot[g[:, 1]] & hook[g[:, 0]])).any())

    def hook_contacts(self) -> list[tuple[str, str]]:
        """The current contacts with the hook, as (body, hook geom) name pairs, sorted.

        The body is the touching geom's: a rope link (``"rope/link12"``) or a robot part
        (``"robot/left/link5"``, the forearm); a pair appears once however many contact points
        it has.
        """
        d, m = self.data, self.model
        out: set[tuple[str, str]] = set()
        hook = self.ids.is_hook_geom
        for a, b in d.contact.geom[: d.ncon]:
            if hook[a] == hook[b]:
                continue
            h, other = (a, b) if hook[a] else (b, a)
            body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[other]))
            out.add((str(body), str(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(h)))))
        return sorted(out)

    def max_stretch(self, links: np.ndarray | None = None, tools: np.ndarray | None = None) -> float:
        """Largest relative stretch of the held chain tool - link centres - tool.

        Segments: tool to end-link centre (nominal half a link) and between adjacent centres
        (nominal one link); ``d / d0 - 1`` maximised. Between links it is zero by construction
        (ball joints); the end segments show the weld's give.
        """
        links = self.link_positions() if links is None else links
        tools = self.tool_positions() if tools is None else tools
        pts = np.concatenate([tools[:1], links, tools[1:]])  # (n + 2, 3)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)  # (n + 1,)
        ll = self.config.link_length_m
        nominal = np.full(len(seg), ll)
        nominal[[0, -1]] = ll / 2
        return float((seg / nominal - 1.0).max())

    def _observe(self) -> np.ndarray:
        return np.concatenate([self.link_positions().ravel(), self.tool_positions().ravel()])

    def _info(self, obs: np.ndarray, u_clipped: bool, ik_err: float, ik_clipped: bool,
              ws_clipped: bool) -> dict[str, Any]:
        links = obs[: 3 * self.n_links].reshape(self.n_links, 3)
        tools = obs[3 * self.n_links:].reshape(2, 3)
        dist = float(np.linalg.norm(links[self.centre_link] - self.goal))
        return {
            "success": dist <= self.goal_radius,
            "distance": dist,
            "in_contact": self.rope_hook_contact(),
            "robot_hook_contact": self.robot_hook_contact(),
            "rope_hook_substeps": self._substep_contacts[0],
            "robot_hook_substeps": self._substep_contacts[1],
            "grippers": tools,
            "commanded": self._p_cmd.copy(),
            "track_error_m": float(np.linalg.norm(tools - self._p_cmd, axis=1).max()),
            "u_clipped": u_clipped,
            "ik_clipped": bool(ik_clipped),
            "workspace_clipped": bool(ws_clipped),
            "ik_error_m": ik_err,
            "max_stretch": self.max_stretch(links, tools),
            "steps": self._steps,
        }

    # ------------------------------------------------------------------ rendering
    def _renderer(self, width: int, height: int) -> mujoco.Renderer:
        key = (int(width), int(height))
        if key not in self._renderers:
            try:
                self._renderers[key] = mujoco.Renderer(self.model, height=key[1], width=key[0])
            except mujoco.FatalError as e:
                raise RuntimeError(
                    "MuJoCo cannot render offscreen here; set MUJOCO_GL=egl (Mesa EGL) or "
                    "MUJOCO_GL=osmesa before mujoco is first imported"
                ) from e
        return self._renderers[key]

    @staticmethod
    def scene_option(groups: tuple[int, ...]) -> mujoco.MjvOption:
        """A render option showing only the geom groups ``groups`` (see :mod:`.scene`)."""
        opt = mujoco.MjvOption()
        opt.geomgroup[:] = 0
        for g in groups:
            opt.geomgroup[g] = 1
        opt.sitegroup[:] = 0
        return opt

    def render_depth_and_segmentation(
        self, groups: tuple[int, ...], camera: str = scene.FIXED_CAMERA
    ) -> tuple[np.ndarray, np.ndarray]:
        """Depth (H, W) m (``inf``: nothing) and geom ids (H, W) (-1: none) of the current state.

        Only geoms in ``groups`` are drawn; a fixed-camera image of ``camera``'s size.
        """
        cfg = self.config
        r = self._renderer(cfg.image_width, cfg.image_height)
        opt = self.scene_option(groups)
        r.update_scene(self.data, camera=camera, scene_option=opt)
        r.enable_depth_rendering()
        depth = r.render().astype(np.float64)
        r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        seg = r.render()
        r.disable_segmentation_rendering()
        far = self.model.vis.map.zfar * self.model.stat.extent
        depth[depth >= 0.999 * far] = np.inf
        ids = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
        return depth, ids

    def render_frame(self) -> Frame:
        """The fixed camera's view of the current scene: depth and rope mask (robot included),
        with the sensor's errors when ``config.depth_noise`` has a model (NaN depth: no reading)."""
        depth, ids = self.render_depth_and_segmentation(
            (scene.GROUP_STATIC, scene.GROUP_ROPE, scene.GROUP_ROBOT, scene.GROUP_BARRIER,
             scene.GROUP_ARM_TOP))
        rope = np.zeros(self.model.ngeom + 1, dtype=bool)
        rope[:-1] = self.ids.is_rope_geom
        mask = rope[ids]
        noise = self.config.depth_noise
        if noise.enabled:
            depth, mask = apply_depth_noise(depth, mask, noise, self._sensor(), self.camera.intrinsics)
        return Frame(depth=depth, mask=mask, camera=self.camera)

    def camera_frame(self) -> Frame | None:
        """What the robot receives from the camera after this step: :meth:`render_frame`, or
        ``None`` when the step's frame was lost (``config.frame_drop_p``; ``info["frame_dropped"]``)."""
        return None if self._frame_lost else self.render_frame()

    def _sensor(self) -> np.random.Generator:
        if self._sensor_rng is None:  # used before any reset: seeded from the env's generator
            self._sensor_rng = np.random.default_rng(int(self.np_random.integers(2**63)))
        return self._sensor_rng

    def render_rgb(self, camera: str = scene.FIXED_CAMERA, width: int = 640,
                   height: int = 480) -> np.ndarray:
        """An RGB image (H, W, 3) uint8 of everything (goal sphere included), for figures."""
        if camera not in (scene.FIXED_CAMERA, scene.SIDE_CAMERA):
            raise ValueError(f"camera must be {scene.FIXED_CAMERA!r} or {scene.SIDE_CAMERA!r}")
        r = self._renderer(width, height)
        r.update_scene(self.data, camera=camera, scene_option=self.scene_option(tuple(range(6))))
        return r.render().copy()

    def _capture_scene(self) -> None:
        # the environment alone: hook, floor, barrier, arm top; no robot, rope or goal. The
        # static geoms' poses exist only after a forward pass (a fresh MjData has none)
        mujoco.mj_forward(self.model, self.data)
        depth, _ = self.render_depth_and_segmentation(
            (scene.GROUP_STATIC, scene.GROUP_BARRIER, scene.GROUP_ARM_TOP))
        noise = self.config.depth_noise
        if noise.enabled and noise.scene:  # one noisy capture of D, its own seeded draws
            depth, _ = apply_depth_noise(depth, None, noise, np.random.default_rng(noise.scene_seed),
                                         self.camera.intrinsics)
        cloud = self.camera.back_project(depth)
        if self.config.crop_cloud:
            lo, hi = np.array(self.config.cloud_low), np.array(self.config.cloud_high)
            cloud = cloud[((cloud >= lo) & (cloud <= hi)).all(axis=1)]
        self._scene_depth, self._scene_cloud = depth, cloud

    @property
    def scene_depth(self) -> np.ndarray:
        """Depth image D (H, W) of the environment without robot and rope (m, ``inf``: nothing;
        NaN: no reading, with ``depth_noise.scene``)."""
        if self._scene_depth is None:
            self._capture_scene()
        return self._scene_depth

    @property
    def scene_cloud(self) -> np.ndarray:
        """Point cloud P (P, 3) of D's pixels in the world frame (cropped: ``crop_cloud``)."""
        if self._scene_cloud is None:
            self._capture_scene()
        return self._scene_cloud


def make_rope_env(config: RopeConfig | None = None, **overrides: Any) -> RopeEnv:
    """Factory for the task registry: ``RopeEnv(config)`` with ``RopeConfig`` overrides.

    Args:
        config: base config (``None``: defaults).
        **overrides: ``RopeConfig`` fields, dotted paths as keys for nested ones
            (``**{"robot.kp": [...]}``), e.g. ``max_steps=100``.
    """
    cfg = RopeConfig() if config is None else config
    if overrides:
        cfg = apply_overrides(cfg, overrides)
    return RopeEnv(cfg)
