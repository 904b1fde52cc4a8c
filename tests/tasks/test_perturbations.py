"""The robustness benchmark's perturbations (issue 24): settings of the world only.

Each perturbation is validated (ConfigError naming the field), recorded in the run's env
options, reachable from ``--set env.<key>`` and Gymnasium's kwargs, changes the world (the
compiled model, a contact, the peg's motion, the camera's frames) and not the nominal model.
The depth-noise model is checked against its stated statistics on a flat wall.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is first imported

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from online_gpis.config import ConfigError, to_dict  # noqa: E402
from online_gpis.experiments.run import make_config  # noqa: E402
from online_gpis.tasks.rope.depth_noise import (  # noqa: E402
    KINECT_DISPARITY_STEP_PX,
    KINECT_FOCAL_BASELINE_PX_M,
    DepthNoiseConfig,
    apply_depth_noise,
    axial_sigma_m,
    depth_edges,
    lateral_sigma_px,
    quantise_depth,
)

#: the rope camera's intrinsics (320 x 240, fovy 50 deg)
_F = 120 / math.tan(math.radians(25))
_K = np.array([[_F, 0.0, 160.0], [0.0, _F, 120.0], [0.0, 0.0, 1.0]])


# ----------------------------------------------------------------------------- settings


@pytest.mark.parametrize(("task", "override", "field"), [
    ("rope", "env.link_mass_scale=0", "env.link_mass_scale"),
    ("rope", "env.joint_stiffness_scale=-1", "env.joint_stiffness_scale"),
    ("rope", "env.joint_damping_scale=-2", "env.joint_damping_scale"),
    ("rope", "env.hook_friction=0", "env.hook_friction"),
    ("rope", "env.frame_drop_p=1", "env.frame_drop_p"),
    ("rope", "env.depth_noise.model=tof", "env.depth_noise.model"),
    ("rope", "env.depth_noise.edge_dropout_p=1.5", "env.depth_noise.edge_dropout_p"),
    ("peg-t", "env.command_gain=0", "env.command_gain"),
    ("peg-u", "env.board_friction_scale=-0.5", "env.board_friction_scale"),
    ("peg-i", "env.command_gain=abc", "env.command_gain"),
])
def test_a_bad_perturbation_is_refused_naming_its_field(task: str, override: str, field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        make_config(task, "gpis", 0, [override])


def test_perturbations_are_recorded_env_options_off_by_default() -> None:
    rope = make_config("rope", "gpis", 0)
    env = to_dict(rope)["env"]
    assert env["link_mass_scale"] == env["joint_stiffness_scale"] == env["joint_damping_scale"] == 1.0
    assert env["hook_friction"] is None and env["frame_drop_p"] == 0.0
    assert env["depth_noise"]["model"] == "none"
    got = make_config("rope", "gpis", 0, ["env.link_mass_scale=2", "env.hook_friction=0.3",
                                          "env.depth_noise.model=kinect", "env.frame_drop_p=0.1"])
    env = to_dict(got)["env"]
    assert env["link_mass_scale"] == 2.0 and env["hook_friction"] == 0.3
    assert env["depth_noise"]["model"] == "kinect" and env["frame_drop_p"] == 0.1
    peg = make_config("peg-t", "tampc", 0, ["env.command_gain=1.2", "env.board_friction_scale=0.5"])
    assert peg.env == {"command_gain": 1.2, "board_friction_scale": 0.5}


def test_the_table_labels_a_perturbed_trial_by_its_setting(tmp_path) -> None:
    import json

    from online_gpis.experiments.table import config_variant

    for name, overrides in (("nominal", []), ("mass2", ["env.link_mass_scale=2"])):
        folder = tmp_path / name
        folder.mkdir()
        cfg = make_config("rope", "gpis", 0, overrides)
        (folder / "config.json").write_text(json.dumps({"config": to_dict(cfg)}))
    assert config_variant(tmp_path / "nominal", {}) == ""
    assert config_variant(tmp_path / "mass2", {}) == "env.link_mass_scale=2"


# ----------------------------------------------------------------------------- depth noise


def test_depth_noise_on_a_flat_wall_has_the_models_axial_statistics() -> None:
    cfg = DepthNoiseConfig(model="kinect", quantise=False)
    for z in (1.0, 2.5):
        wall = np.full((240, 320), z)  # a fronto-parallel wall: constant depth along the axis
        got, _ = apply_depth_noise(wall, None, cfg, np.random.default_rng(0), _K)
        err = got - z
        assert np.isfinite(got).all()  # no edges on a wall that fills the image
        sigma = 0.0012 + 0.0019 * (z - 0.4) ** 2  # Nguyen et al. 2012, theta <= 60 deg
        assert abs(err.mean()) < 4 * sigma / math.sqrt(err.size)
        assert err.std() == pytest.approx(sigma, rel=0.02)
    assert float(axial_sigma_m(np.array(1.0))) == pytest.approx(0.0012 + 0.0019 * 0.36)
    assert float(axial_sigma_m(np.array(1.0), math.radians(70))) > float(axial_sigma_m(np.array(1.0)))
    assert float(lateral_sigma_px(0.0)) == 0.8


def test_axial_scale_scales_the_noise() -> None:
    wall = np.full((240, 320), 1.5)
    got, _ = apply_depth_noise(wall, None, DepthNoiseConfig(model="kinect", quantise=False, axial_scale=2.0),
                               np.random.default_rng(1), _K)
    assert (got - 1.5).std() == pytest.approx(2 * (0.0012 + 0.0019 * 1.1**2), rel=0.02)


def test_disparity_quantisation_steps_grow_with_depth_squared() -> None:
    z = np.linspace(0.8, 2.0, 20001)
    q = quantise_depth(z)
    fb, s = KINECT_FOCAL_BASELINE_PX_M, KINECT_DISPARITY_STEP_PX
    d = fb / q
    np.testing.assert_allclose(d / s, np.round(d / s), atol=1e-6)  # on the disparity grid
    for at in (1.0, 1.8):
        levels = np.unique(np.round(q[np.abs(z - at) < 0.05], 9))
        step = np.diff(levels).mean()
        assert step == pytest.approx(at**2 * s / fb, rel=0.1)
    assert np.abs(q - z).max() <= 2.0**2 * s / fb  # within a step
    assert np.isinf(quantise_depth(np.array([np.inf]))).all()


def test_missing_pixels_only_at_depth_edges_at_the_set_rate() -> None:
    step = np.full((240, 320), 1.0)
    step[:, 160:] = 1.5  # a depth edge between columns 159 and 160
    step[:10, :] = np.inf  # nothing seen at the top: a silhouette edge on row 10
    edges = depth_edges(step, 0.03)
    assert edges[10:, 159].all() and edges[10:, 160].all() and edges[10, :].all()
    assert not edges[20:, :150].any() and not edges[:10].any()
    cfg = DepthNoiseConfig(model="kinect", edge_dropout_p=0.4)
    mask = np.zeros_like(step, dtype=bool)
    mask[:, 160:] = True
    got, got_mask = apply_depth_noise(step, mask, cfg, np.random.default_rng(2), _K)
    lost = np.isnan(got)
    assert not lost[~edges].any()
    assert lost[edges].mean() == pytest.approx(0.4, abs=4 * math.sqrt(0.4 * 0.6 / edges.sum()))
    assert not (got_mask & lost).any()  # a pixel with no reading is in no segmentation


def test_model_none_is_exact_and_draws_nothing() -> None:
    rng = np.random.default_rng(3)
    state = rng.bit_generator.state
    depth = np.random.default_rng(4).uniform(0.5, 2.0, (24, 32))
    got, mask = apply_depth_noise(depth, np.ones((24, 32), bool), DepthNoiseConfig(), rng, _K)
    np.testing.assert_array_equal(got, depth)
    assert mask.all() and rng.bit_generator.state == state


# ----------------------------------------------------------------------------- the tracker


def test_the_tracker_keeps_its_last_estimate_on_a_lost_frame() -> None:
    from online_gpis.perception import Sensors
    from online_gpis.tracking.rope_estimator import CDCPDEstimator

    n, ll = 25, 0.04
    links = np.stack([np.full(n, 0.75), 0.48 - ll * np.arange(n), np.full(n, 0.7)], axis=1)  # (25, 3)
    tools = np.array([[0.75, 0.5, 0.7], [0.75, 0.5 - n * ll, 0.7]])
    obs = np.concatenate([links.ravel(), tools.ravel()])
    est = CDCPDEstimator(n, ll, 0.01)
    first = est.reset(obs, Sensors(None, {"tools": tools}))
    for k in range(1, 4):
        again = est.update(Sensors(None, {"tools": tools}))  # a lost frame: no points
        # the last estimate, up to the constraint step's projection (< 0.1 mm)
        np.testing.assert_allclose(again, first, atol=1e-4)
        assert est.diagnostics["event"] == "empty" and est.diagnostics["n_empty"] == k


# ----------------------------------------------------------------------------- the rope world


@pytest.mark.sim
def test_rope_scales_change_the_compiled_model_only_when_set() -> None:
    pytest.importorskip("mujoco")
    from online_gpis.tasks.rope import RopeConfig
    from online_gpis.tasks.rope.env import build_model

    base = build_model(RopeConfig())
    got = build_model(RopeConfig(link_mass_scale=2.0, joint_stiffness_scale=10.0, joint_damping_scale=5.0))
    links = [i for i in range(base.nbody) if (base.body(i).name or "").startswith("rope/link")]
    balls = [j for j in range(base.njnt) if (base.joint(j).name or "").startswith("rope/ball")]
    assert len(links) == 25 and len(balls) == 24
    np.testing.assert_array_equal(got.body_mass[links], 2 * base.body_mass[links])
    np.testing.assert_allclose(got.jnt_stiffness[balls], 10 * base.jnt_stiffness[balls], rtol=1e-12)
    dofs = np.concatenate([np.arange(base.jnt_dofadr[j], base.jnt_dofadr[j] + 3) for j in balls])
    np.testing.assert_allclose(got.dof_damping[dofs], 5 * base.dof_damping[dofs], rtol=1e-12)
    assert base.body_mass[links][0] == 0.008 and base.jnt_stiffness[balls][0] == 0.005
    others = [i for i in range(base.nbody) if i not in links]
    np.testing.assert_array_equal(got.body_mass[others], base.body_mass[others])
    # off: the default config compiles to the same numbers as a config that names the defaults
    same = build_model(RopeConfig(link_mass_scale=1.0, hook_friction=None))
    for name in ("body_mass", "jnt_stiffness", "dof_damping", "geom_friction", "geom_priority"):
        np.testing.assert_array_equal(getattr(same, name), getattr(base, name))


def _rope_hook_frictions(**overrides) -> list[float]:
    from online_gpis.tasks.rope import make_rope_env

    env = make_rope_env(**overrides)
    try:
        env.reset(seed=0)
        lift = np.array([0.0, 0.0, 0.02, 0.0, 0.0, 0.02])
        for _ in range(40):  # straight up: caught under the hook's arm within ~22 steps
            _, _, _, _, info = env.step(lift)
            if info["in_contact"]:
                break
        d, ids = env.data, env.ids
        g = d.contact.geom[: d.ncon]
        pair = (ids.is_rope_geom[g[:, 0]] & ids.is_hook_geom[g[:, 1]]) | (
            ids.is_rope_geom[g[:, 1]] & ids.is_hook_geom[g[:, 0]])
        return [float(f) for f in d.contact.friction[: d.ncon][pair, 0]]
    finally:
        env.close()


@pytest.mark.sim
def test_hook_friction_is_the_rope_hook_contacts_friction_below_and_above_the_ropes() -> None:
    pytest.importorskip("mujoco")
    nominal = _rope_hook_frictions()
    assert nominal and set(nominal) == {0.8}
    for mu in (0.3, 1.5):  # 0.3 is below the rope's own 0.8: MuJoCo's max rule would give 0.8
        got = _rope_hook_frictions(hook_friction=mu)
        assert got and set(got) == {mu}


@pytest.mark.sim
def test_rope_binding_keeps_the_nominal_model_and_the_prior() -> None:
    pytest.importorskip("mujoco")
    from online_gpis.experiments.run import bind_task

    base = bind_task(make_config("rope", "gpis", 0))
    got = bind_task(make_config("rope", "gpis", 0, ["env.link_mass_scale=2", "env.joint_damping_scale=5",
                                                   "env.hook_friction=1.5", "env.frame_drop_p=0.2"]))
    try:
        assert got.env.config.link_mass_scale == 2.0
        dtype = make_config("rope", "gpis", 0).mppi.torch_dtype
        x = torch.randn(7, 81, dtype=dtype) * 0.1 + 0.5
        u = torch.randn(7, 6, dtype=dtype) * 0.01
        torch.testing.assert_close(got.dynamics(x, u), base.dynamics(x, u), rtol=0, atol=0)
        np.testing.assert_array_equal(got.scene_cloud, base.scene_cloud)  # the voxel prior's P
        np.testing.assert_array_equal(got.scene_depth, base.scene_depth)  # the labeller's D
    finally:
        base.env.close()
        got.env.close()


@pytest.mark.sim
def test_frames_are_lost_at_rate_p_seeded_and_noise_changes_only_the_frame() -> None:
    pytest.importorskip("mujoco")
    from online_gpis.tasks.rope import make_rope_env

    def run(seed: int, steps: int) -> tuple[list[bool], list[bool]]:
        env = make_rope_env(frame_drop_p=0.3)
        try:
            env.reset(seed=seed)
            lost, none = [], []
            for _ in range(steps):
                _, _, _, _, info = env.step(np.zeros(6))
                lost.append(info["frame_dropped"])
                none.append(env.camera_frame() is None)
            return lost, none
        finally:
            env.close()

    lost, none = run(0, 150)
    assert lost == none  # the frame is None exactly on the steps the info marks as lost
    assert np.mean(lost) == pytest.approx(0.3, abs=4 * math.sqrt(0.3 * 0.7 / 150))
    assert run(0, 30)[0] == lost[:30]  # seeded by the env's seed
    # depth noise: the same world, a different reading of it
    exact = make_rope_env()
    noisy = make_rope_env(**{"depth_noise.model": "kinect"})
    try:
        a, _ = exact.reset(seed=0)
        b, _ = noisy.reset(seed=0)
        np.testing.assert_array_equal(a, b)
        fa, fb = exact.render_frame(), noisy.render_frame()
        both = np.isfinite(fa.depth) & np.isfinite(fb.depth)
        assert both.mean() > 0.3 and 0 < np.median(np.abs(fa.depth - fb.depth)[both]) < 0.02
        np.testing.assert_array_equal(exact.scene_depth, noisy.scene_depth)  # D stays exact
    finally:
        exact.close()
        noisy.close()


@pytest.mark.sim
def test_gymnasium_ids_take_the_perturbations() -> None:
    pytest.importorskip("mujoco")
    import gymnasium as gym

    import online_gpis

    online_gpis.register_envs()
    env = gym.make("online_gpis/Rope-v0", link_mass_scale=0.5, depth_noise={"model": "kinect"})
    try:
        cfg = env.unwrapped.config
        assert cfg.link_mass_scale == 0.5 and cfg.depth_noise.model == "kinect"
        link = env.unwrapped.ids.link_bodies[0]
        assert env.unwrapped.model.body_mass[link] == pytest.approx(0.004)
    finally:
        env.close()
    peg = gym.make("online_gpis/PegT-v0", command_gain=1.2, board_friction_scale=2.0)
    try:
        assert peg.unwrapped.config.command_gain == 1.2
        assert peg.unwrapped.config.board_contact_friction == pytest.approx(0.6)
    finally:
        peg.close()


# ----------------------------------------------------------------------------- the peg world


def _peg_moves(**overrides) -> tuple[np.ndarray, float]:
    from online_gpis.tasks.peg.env import make_peg_env

    env = make_peg_env("empty", **overrides)
    try:
        env.reset(seed=0)
        board = env.scene.ids.board[0]
        friction = env.scene.client.getDynamicsInfo(board, -1)[1]
        xs = [env.scene.hand_pos()[:2]]
        for _ in range(4):
            env.step(np.array([1.0, 0.0]))
            xs.append(env.scene.hand_pos()[:2])
        return np.diff(np.array(xs), axis=0), float(friction)
    finally:
        env.close()


@pytest.mark.sim
def test_peg_gain_scales_the_executed_displacement_and_friction_the_board() -> None:
    pytest.importorskip("pybullet")
    base, mu = _peg_moves()
    assert mu == pytest.approx(0.3)
    for gain in (0.8, 1.2):
        got, mu_g = _peg_moves(command_gain=gain)
        assert mu_g == mu
        ratio = got[1:, 0].sum() / base[1:, 0].sum()  # after the first step's start-up
        assert ratio == pytest.approx(gain, rel=0.05)
    _, mu_half = _peg_moves(board_friction_scale=0.5)
    assert mu_half == pytest.approx(0.15)


@pytest.mark.sim
def test_peg_binding_keeps_the_nominal_model() -> None:
    pytest.importorskip("pybullet")
    from online_gpis.experiments.run import bind_task

    cfg = make_config("peg-t", "gpis", 0)
    base = bind_task(cfg)
    got = bind_task(make_config("peg-t", "gpis", 0, ["env.command_gain=1.2", "env.board_friction_scale=2"]))
    try:
        assert got.env.config.command_gain == 1.2
        x = torch.randn(9, 5, dtype=cfg.mppi.torch_dtype)
        u = torch.rand(9, 2, dtype=cfg.mppi.torch_dtype) * 2 - 1
        torch.testing.assert_close(got.dynamics(x, u), base.dynamics(x, u), rtol=0, atol=0)
    finally:
        base.env.close()
        got.env.close()
