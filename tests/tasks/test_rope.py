"""Rope task: the physical checks of the scene, the camera, IK, the Gymnasium contract and data."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is first imported

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("mujoco")

from online_gpis.config import ConfigError  # noqa: E402
from online_gpis.tasks.rope import RopeConfig, collect_rope_dynamics, make_rope_env  # noqa: E402
from online_gpis.tasks.rope import scene as rope_scene  # noqa: E402
from online_gpis.tasks.rope.checks import force_limit_check, scripted_escape  # noqa: E402

pytestmark = pytest.mark.sim

MAX_STRETCH = 0.03


@pytest.fixture(scope="module")
def env():
    e = make_rope_env()
    yield e
    e.close()


def _centre(obs: np.ndarray) -> np.ndarray:
    return obs[3 * 12:3 * 13]


# --------------------------------------------------------------------------- contract
def test_spaces_reset_and_determinism(env):
    obs, info = env.reset(seed=0)
    assert env.nx == 81 and env.nu == 6 and env.n_links == 25 and env.centre_link == 12
    assert obs.shape == (81,) and obs.dtype == np.float64 and env.observation_space.contains(obs)
    assert env.action_space.shape == (6,) and np.allclose(env.action_space.high, 0.02)
    for key in ("success", "distance", "in_contact", "grippers", "ik_clipped", "ik_error_m",
                "u_clipped", "max_stretch", "robot_hook_contact"):
        assert key in info
    assert not info["robot_hook_contact"] and env.hook_contacts() == []  # the settled start
    assert info["grippers"].shape == (2, 3)
    np.testing.assert_allclose(obs[75:].reshape(2, 3), info["grippers"])
    # settled start: tools near y +-0.3, the rope hanging between them under the hook
    assert np.allclose(np.abs(info["grippers"][:, 1]), 0.3, atol=0.03)
    assert 0.30 < _centre(obs)[2] < 0.40 and not info["success"]
    again, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, again)
    other, _ = env.reset(seed=1)
    assert np.abs(other - obs).max() > 0.005
    with pytest.raises(ValueError):
        env.reset(seed=0, options={"start": 1})


def test_action_is_clipped_and_step_returns_gym_tuple(env):
    env.reset(seed=0)
    before = env.commanded_tools
    obs, reward, terminated, truncated, info = env.step(np.array([0.5, 0, 0, 0, 0, -0.5]))
    assert info["u_clipped"] and not info["ik_clipped"]
    moved = env.commanded_tools - before
    np.testing.assert_allclose(moved, [[0.02, 0, 0], [0, 0, -0.02]], atol=1e-3)
    assert reward == pytest.approx(-info["distance"]) and not terminated and not truncated
    with pytest.raises(ValueError):
        env.step(np.zeros(5))


# --------------------------------------------------------------------------- physical checks
def test_straight_lift_is_caught_by_the_hook(env):
    cfg = env.config
    obs, info = env.reset(seed=0)
    assert info["rope_hook_substeps"] == info["robot_hook_substeps"] == 0
    best, stretch, contact, substeps = np.inf, 0.0, False, []
    for _ in range(150):
        obs, _, terminated, _, info = env.step(np.array([0, 0, 0.01, 0, 0, 0.01]))
        best = min(best, info["distance"])
        stretch = max(stretch, info["max_stretch"])
        contact |= info["in_contact"]
        if info["in_contact"]:  # the rope's contacts, as hook_contacts names them
            assert any(who.startswith("rope/link") for who, _ in env.hook_contacts())
        # the substeps touching the hook: the step's end is its last substep
        n = info["rope_hook_substeps"]
        assert 0 <= n <= cfg.substeps and (n >= 1 if info["in_contact"] else n < cfg.substeps)
        substeps.append(n)
        assert not terminated
    assert contact and best > 0.1
    # counted per substep, not copied from the step's end: the first touch begins inside a step
    first = next(n for n in substeps if n > 0)
    assert 0 < first < cfg.substeps
    arm_bottom = cfg.arm_pos[2] - cfg.arm_half[2]
    assert _centre(obs)[2] < arm_bottom  # still under the arm
    assert stretch < MAX_STRETCH


def test_scripted_escape_reaches_the_goal(env):
    step, infos = scripted_escape(env, seed=3)
    assert step is not None and step <= 110, f"escape failed, closest {min(i['distance'] for i in infos)}"
    assert not any(i["ik_clipped"] for i in infos)
    assert max(i["max_stretch"] for i in infos) < MAX_STRETCH


def test_force_limits_keep_the_rope_from_tunnelling():
    # workspace opened up to z 1.4 and the tools commanded to z 1.3: only the actuator force
    # limits stand in the way (with unlimited force the rope is pulled through above z 1.19)
    cfg = RopeConfig()
    out = force_limit_check(seed=0, z_m=1.3, steps=60)
    assert out["highest_centre_z"] < cfg.arm_pos[2] + cfg.arm_half[2]
    assert out["deepest_penetration_m"] < 0.002
    assert out["commanded_z"] > 1.25  # the command went far up ...
    assert out["actual_z"] < 1.2  # ... the force-limited arms stalled
    assert out["max_stretch"] < MAX_STRETCH


@pytest.mark.parametrize("collide", [True, False])
def test_the_robot_collides_with_the_hook(collide):
    """Robot geoms overlapping the hook make contacts (so arms and tools cannot pass through it);
    with ``robot.collide_with_hook=false`` (the scene before it) they make none. Robot geoms never
    touch the rope, the floor or each other."""
    import mujoco

    from online_gpis.tasks.rope.robot import robot_geom_ids

    e = make_rope_env(**{"robot.collide_with_hook": collide})
    try:
        e.reset(seed=0)
        m, d = e.model, e.data
        robot = set(robot_geom_ids(m).tolist())
        hook = set(e.ids.hook_geoms.tolist())
        # the left tool inside the hook's arm (joints set by the IK, kinematics only)
        res = e.ik.solve(e.joint_targets, np.array([[0.75, 0.0, 0.80], [0.60, -0.30, 0.70]]),
                         iterations=200)
        d.qpos[e._robot_qadr] = res.q
        mujoco.mj_forward(m, d)
        pairs = [tuple(sorted((int(a), int(b)))) for a, b in d.contact.geom[: d.ncon]]
        robot_hook = [p for p in pairs if (p[0] in robot) != (p[1] in robot) and (set(p) & hook)]
        robot_other = [p for p in pairs if (set(p) & robot) and not (set(p) & hook)]
        assert bool(robot_hook) == collide, pairs
        assert not robot_other
        # the env's own reading of the same contacts (info["robot_hook_contact"], hook_contacts)
        assert e.robot_hook_contact() == collide and not e.rope_hook_contact()
        touching = e.hook_contacts()
        assert all(who.startswith("robot/left/") for who, _ in touching) and bool(touching) == collide
        assert {h for _, h in touching} <= {"hook/pole", "hook/arm", "hook/tip", "hook/tip_lower"}
    finally:
        e.close()


def test_the_lower_tip_is_part_of_the_hook(env):
    cfg = env.config
    names = [b[0] for b in cfg.hook_boxes()]
    assert names == ["hook/pole", "hook/arm", "hook/tip", "hook/tip_lower"]
    assert len(env.ids.hook_geoms) == 4
    _, centre, half = cfg.hook_boxes()[3]
    assert centre[2] + half[2] == pytest.approx(cfg.arm_pos[2] - cfg.arm_half[2])  # under the arm
    assert 2 * half[2] == pytest.approx(cfg.tip_below_m)
    assert [b[0] for b in RopeConfig(tip_below_m=0.0).hook_boxes()] == names[:3]


# --------------------------------------------------------------------------- camera
def test_barrier_hides_the_arm_top_not_the_rope(env):
    import mujoco

    env.reset(seed=0)
    m = env.model
    s = rope_scene
    without = env.render_depth_and_segmentation((s.GROUP_STATIC, s.GROUP_ARM_TOP))[1]
    with_b = env.render_depth_and_segmentation((s.GROUP_STATIC, s.GROUP_BARRIER, s.GROUP_ARM_TOP))[1]
    for name in (s.ARM_TOP_GEOM, s.TIP_GEOM):
        gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        seen = without == gid
        assert seen.sum() > 50, name
        assert (with_b[seen] != gid).mean() > 0.99, name
    rope_alone = np.isin(env.render_depth_and_segmentation((s.GROUP_ROPE,))[1], env.ids.link_geoms)
    frame = env.render_frame()
    assert frame.depth.shape == frame.mask.shape == (240, 320)
    assert (frame.mask & rope_alone).sum() / rope_alone.sum() > 0.8  # the right arm hides a bit
    no_robot = env.render_depth_and_segmentation(
        (s.GROUP_STATIC, s.GROUP_ROPE, s.GROUP_BARRIER, s.GROUP_ARM_TOP))[1]
    # without the robot only the hook covers the rope: its lower tip (visible, in front of the
    # rope's left half at the start) hides ~6 % of the rope's pixels, the barrier none
    assert (np.isin(no_robot, env.ids.link_geoms) & rope_alone).sum() / rope_alone.sum() > 0.9
    no_barrier = env.render_depth_and_segmentation((s.GROUP_STATIC, s.GROUP_ROPE, s.GROUP_ARM_TOP))[1]
    assert (np.isin(no_robot, env.ids.link_geoms) == np.isin(no_barrier, env.ids.link_geoms)).all()


def test_depth_is_along_the_optical_axis_and_cloud_round_trips(env):
    cfg = env.config
    depth, cam = env.scene_depth, env.camera
    assert depth.shape == (cfg.image_height, cfg.image_width)
    # points on the pole's camera-facing side project to pixels whose depth is their z
    pts = np.array([[0.9, -0.02, z] for z in np.linspace(0.1, 0.7, 7)])
    u, v, z = cam.project(pts)
    assert ((u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)).all()
    np.testing.assert_allclose(depth[np.floor(v).astype(int), np.floor(u).astype(int)], z, atol=0.005)
    cloud = env.scene_cloud
    assert cloud.ndim == 2 and cloud.shape[1] == 3 and len(cloud) > 1000
    assert (cloud >= np.array(cfg.cloud_low)).all() and (cloud <= np.array(cfg.cloud_high)).all()
    cu, cv, cz = cam.project(cloud)
    np.testing.assert_allclose(cz, depth[np.floor(cv).astype(int), np.floor(cu).astype(int)], atol=1e-6)
    # every back-projected pixel lies on the floor or on a box surface; the barrier (visual
    # only) is in D too
    boxes = [(c, h) for _, c, h in cfg.hook_boxes()] + [
        (cfg.arm_top_pos, cfg.arm_top_half), (cfg.barrier_pos, cfg.barrier_half)]
    dist = [np.abs(cloud[:, 2])]
    for centre, half in boxes:
        q = np.abs(cloud - np.array(centre)) - np.array(half)
        dist.append(np.abs(np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)))
    dist = np.stack(dist)  # (1 + boxes, P)
    assert np.quantile(dist.min(axis=0), 0.99) < 0.003 and dist.min(axis=0).max() < 0.01
    assert (dist.argmin(axis=0) == len(boxes)).sum() > 20  # barrier pixels


# --------------------------------------------------------------------------- IK
def test_ik_reaches_targets_and_flags_unreachable(env):
    env.reset(seed=0)
    target = env.commanded_tools + np.array([[-0.02, 0.01, 0.02], [-0.01, -0.02, 0.02]])
    res = env.ik.solve(env.joint_targets, target)
    assert res.error_m.max() < 1e-3 and res.q.shape == (16,)
    assert ((res.q >= env.ik.lower) & (res.q <= env.ik.upper)).all()
    for _ in range(5):
        _, _, _, _, info = env.step(np.array([-0.02, 0.01, 0.02, -0.01, -0.02, 0.02]) / 5)
        # unclipped, the joint targets command the step's displacement within the IK's tolerance
        np.testing.assert_allclose(info["u_applied"], np.array([-0.02, 0.01, 0.02, -0.01, -0.02, 0.02]) / 5,
                                   atol=1e-3)
    for _ in range(5):
        _, _, _, _, info = env.step(np.zeros(6))
    assert info["ik_error_m"] < 1e-3 and not info["ik_clipped"]
    assert np.linalg.norm(info["grippers"] - info["commanded"], axis=1).max() < 2e-3
    far = env.ik.solve(env.joint_targets, np.array([[1.6, 0.3, 1.0], [1.6, -0.3, 1.0]]))
    assert far.error_m.min() > env.config.ik_tol_m
    # a command outside the workspace box is clipped and flagged
    env.reset(seed=0)
    for _ in range(20):
        _, _, _, _, info = env.step(np.array([0, 0, -0.02, 0, 0, -0.02]))
    assert info["ik_clipped"] and info["workspace_clipped"]
    assert info["commanded"][:, 2].min() == pytest.approx(env.config.workspace_low[2], abs=1e-3)
    assert abs(info["u_applied"][2]) < 1e-3 and abs(info["u_applied"][5]) < 1e-3  # at the floor


# --------------------------------------------------------------------------- config and data
def test_config_validation_and_overrides():
    with pytest.raises(ConfigError):
        RopeConfig(n_links=24)
    with pytest.raises(ConfigError):
        RopeConfig(max_separation_m=1.5)
    with pytest.raises(ConfigError):
        RopeConfig(workspace_low=(1.0, 0.0, 0.0), workspace_high=(0.5, 1.0, 1.0))
    with pytest.raises(ConfigError):
        make_rope_env(step_limit_m=-1.0)


def test_free_rope_dynamics_data():
    cfg = RopeConfig()
    data = collect_rope_dynamics(2, 15, seed=0, settle_steps=3)
    again = collect_rope_dynamics(2, 15, seed=0, settle_steps=3)
    assert data.X.shape == data.X_next.shape == (30, 81) and data.u.shape == (30, 6)
    assert data.episode.tolist() == [0] * 15 + [1] * 15
    np.testing.assert_array_equal(data.X, again.X)
    np.testing.assert_allclose(data.X_next[:, 75:] - data.X[:, 75:], data.u, atol=1e-12)
    assert np.linalg.norm(data.u.reshape(-1, 2, 3), axis=2).max() <= 0.02 + 1e-12
    tools = data.X_next[:, 75:].reshape(-1, 2, 3)
    assert (tools >= np.array(cfg.workspace_low) - 1e-9).all()
    assert (tools <= np.array(cfg.workspace_high) + 1e-9).all()
    assert np.linalg.norm(tools[:, 0] - tools[:, 1], axis=1).max() <= cfg.max_separation_m + 1e-9
    # consecutive steps of an episode chain up
    np.testing.assert_array_equal(data.X[1:15], data.X_next[:14])


def test_an_unstable_simulation_raises_in_step():
    """MuJoCo resets a diverging simulation itself; the env's step says so instead of returning
    the reset state (a Gymnasium user has no run loop to check it)."""
    from online_gpis.sim_checks import UnstableSimulation

    e = make_rope_env(timestep_s=0.5)
    try:
        e.reset(seed=0)
        with pytest.raises(UnstableSimulation, match="unstable simulation"):
            for _ in range(5):
                e.step(np.full(6, 0.02))
    finally:
        e.close()
