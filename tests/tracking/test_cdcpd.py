"""CDCPD2 rope tracking on synthetic point clouds with known answers (no simulator), plus one
short tracked episode in the MuJoCo rope env (``sim``)."""

from __future__ import annotations

import os
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from online_gpis.config import ConfigError
from online_gpis.perception import Camera, Frame, Sensors
from online_gpis.tracking.cdcpd import (
    CDCPDConfig,
    CDCPDTracker,
    box_signed_distance,
    diminishing_rigidity_prediction,
    gaussian_kernel,
    lle_weights,
    occlusion_exponent,
    straight_template,
    voxel_downsample,
)
from online_gpis.tracking.registry import ESTIMATORS, make_estimator
from online_gpis.tracking.rope_estimator import CDCPDEstimator, RopeTrackingConfig, make_cdcpd_estimator

M, LINK = 25, 0.04
TEMPLATE = straight_template(M, LINK)
LINE = TEMPLATE + np.array([0.5, 0.48, 0.7])  # a straight rope in the world


def dense(nodes: np.ndarray, per_edge: int = 10, noise: float = 0.002, seed: int = 0) -> np.ndarray:
    """Points along the chain (per_edge per edge), with Gaussian noise (m): (P, 3)."""
    s = np.linspace(0.0, 1.0, per_edge, endpoint=False)[:, None]
    pts = np.concatenate([nodes[i] + s * (nodes[i + 1] - nodes[i]) for i in range(len(nodes) - 1)]
                         + [nodes[-1:]])
    return pts + np.random.default_rng(seed).normal(0.0, noise, pts.shape)


def edge_index(per_edge: int = 10) -> np.ndarray:
    """For each point of :func:`dense`, the edge it lies on (the last point: node M - 1)."""
    return np.r_[np.repeat(np.arange(M - 1), per_edge), M - 1]


def u_shape(radius: float = 0.12) -> np.ndarray:
    """A hanging U (M, 3) with link spacing LINK: two vertical arms and a half-circle bottom."""
    s = np.arange(M) * LINK
    arm = (s[-1] - np.pi * radius) / 2
    out = []
    for si in s:
        if si < arm:
            out.append([0.0, radius, -si])
        elif si < arm + np.pi * radius:
            th = (si - arm) / radius
            out.append([0.0, radius * np.cos(th), -arm - radius * np.sin(th)])
        else:
            out.append([0.0, -radius, -arm + (si - arm - np.pi * radius)])
    return np.array(out) + np.array([0.5, 0.0, 0.9])


def errors(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=1)


def edges(y: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(y, axis=0), axis=1)


def tracker(**kw) -> CDCPDTracker:
    return CDCPDTracker(TEMPLATE, CDCPDConfig(**kw), rope_radius_m=0.01)


# ----------------------------------------------------------------------------- building blocks


def test_voxel_downsample_takes_the_mean_per_voxel():
    pts = np.array([[0.001, 0.001, 0.001], [0.009, 0.009, 0.009], [0.031, 0.0, 0.0]])
    out = voxel_downsample(pts, 0.02)
    assert out.shape == (2, 3)
    np.testing.assert_allclose(sorted(out[:, 0]), [0.005, 0.031])
    assert voxel_downsample(np.zeros((0, 3)), 0.02).shape == (0, 3)


def test_kernel_and_lle_weights():
    g = gaussian_kernel(TEMPLATE, beta=1.0, scale_m=0.5)
    np.testing.assert_allclose(g, g.T)
    np.testing.assert_allclose(np.diag(g), 1.0)
    np.testing.assert_allclose(g[0, 1], np.exp(-((LINK / 0.5) ** 2) / 2))
    lw = lle_weights(TEMPLATE, k=8)
    np.testing.assert_allclose(lw.sum(1), 1.0)
    assert ((lw != 0).sum(1) == 8).all() and np.diag(lw).max() == 0
    # weights summing to 1 on collinear neighbours rebuild any straight line
    line = straight_template(M, 0.05, (1.0, 2.0, 3.0)) + 7.0
    np.testing.assert_allclose(lw @ line, line, atol=1e-3)


def test_box_signed_distance():
    sdf = box_signed_distance(np.array([[0.0, 0.0, 0.0]]), np.array([[0.1, 0.1, 0.1]]))
    d, g = sdf(np.array([[0.3, 0.0, 0.0], [0.0, 0.05, 0.0], [0.2, 0.2, 0.0]]))
    np.testing.assert_allclose(d, [0.2, -0.05, np.sqrt(0.02)])
    np.testing.assert_allclose(g, [[1, 0, 0], [0, 1, 0], [np.sqrt(0.5), np.sqrt(0.5), 0]])


def test_config_validation():
    with pytest.raises(ConfigError, match="outlier_weight"):
        CDCPDConfig(outlier_weight=1.0)
    with pytest.raises(ConfigError, match="constraint_solver"):
        CDCPDConfig(constraint_solver="magic")
    with pytest.raises(ConfigError, match="max_iterations"):
        CDCPDConfig(max_iterations=0)
    with pytest.raises(ConfigError, match="obstacles"):
        RopeTrackingConfig(obstacles="table")
    with pytest.raises(RuntimeError, match="reset"):
        tracker().step(dense(LINE), LINE[[0, -1]])


# ----------------------------------------------------------------------------- tracking


def test_shifted_straight_rope_converges_to_the_truth():
    tr = tracker()
    tr.reset(LINE)
    truth = LINE + np.array([0.03, -0.02, 0.03])
    for _ in range(2):
        res = tr.step(dense(truth), truth[[0, -1]])
    assert res.event == "ok" and 1 <= res.iterations < 100
    e = errors(res.nodes, truth)
    assert e.max() < 0.01, e


def test_bent_rope_u_shape():
    u = u_shape()
    tr = tracker()
    tr.reset(u + np.array([0.03, 0.02, 0.0]))  # 3.6 cm off (a shift along the arms is ambiguous)
    for k in range(3):
        res = tr.step(dense(u, seed=k), u[[0, -1]])
    e = errors(res.nodes, u)
    assert res.event == "ok"
    # the default tracker's floor on a still U: ~1 cm, mostly nodes sliding along the arms
    assert e.mean() < 0.015 and e.max() < 0.035, e


def test_occluded_part_stays_smooth_and_near_the_truth():
    """The earlier point-distance prior (an option): no frame is needed."""
    u = u_shape()
    moved = u + np.array([0.02, 0.0, 0.02])
    pts = dense(moved)
    seen = ~np.isin(edge_index(), np.arange(8, 17))  # links 8-16 hidden
    tr = tracker(visibility_prior="distance", edge_slack=0.02)
    tr.reset(u)
    res = tr.step(pts[seen], moved[[0, -1]])
    y = res.nodes
    e = errors(y, moved)
    assert e[8:17].max() < 0.03, e  # moved 2.8 cm; followed, not left behind or collapsed
    assert e[8:17].max() < errors(u, moved)[8:17].min()
    ln = edges(y)
    assert ln.max() <= LINK * (1 + tr.cfg.edge_slack) + 1e-5
    assert ln.min() > 0.7 * LINK  # no collapse onto the visible arms
    # smooth: the turn between consecutive edges stays near the true half-circle's (~19 deg)
    d = np.diff(y, axis=0)
    cos = (d[1:] * d[:-1]).sum(1) / np.linalg.norm(d[1:], axis=1) / np.linalg.norm(d[:-1], axis=1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1)))[7:16].max() < 40


def test_grippers_pin_the_end_nodes():
    tr = tracker()
    tr.reset(LINE)
    grip = LINE[[0, -1]] + np.array([[0.0, 0.0, 0.04], [0.0, 0.0, -0.04]])
    res = tr.step(dense(LINE), grip)
    np.testing.assert_allclose(res.nodes[[0, -1]], grip, atol=1e-6)
    tr = tracker(pin_radius_m=0.02)
    tr.reset(LINE)
    res = tr.step(dense(LINE), grip)
    assert (errors(res.nodes[[0, -1]], grip) <= 0.02 + 1e-6).all()


@pytest.mark.parametrize("solver", ["qp", "projection"])
def test_edge_lengths_are_bounded(solver):
    tr = tracker(constraint_solver=solver, projection_iterations=3000)
    stretched = LINE * np.array([1.0, 1.3, 1.0])  # every edge 30 % too long
    y, fallback = tr.constrain(stretched, LINE[[0, -1]])
    assert not fallback
    assert edges(y).max() <= LINK * (1 + tr.cfg.edge_slack) + 1e-5
    np.testing.assert_allclose(y[[0, -1]], LINE[[0, -1]], atol=1e-6)


def test_minimum_edge_ratio_spreads_bunched_nodes():
    bunched = LINE.copy()
    bunched[1:12] = LINE[0] + (LINE[1:12] - LINE[0]) * 0.5  # the first edges half as long
    for solver in ("qp", "projection"):
        tr = tracker(min_edge_ratio=0.9, constraint_solver=solver, projection_iterations=3000)
        tr.reset(LINE)
        y, _ = tr.constrain(bunched, LINE[[0, -1]])
        assert edges(y).min() >= 0.9 * LINK - 1e-5, solver


def test_projection_is_close_to_the_qp():
    """The iterated projection lands near the QP's exact closest feasible chain."""
    rng = np.random.default_rng(1)
    u = u_shape()
    target = u * np.array([1.0, 1.15, 1.1]) + rng.normal(0, 0.01, u.shape)
    grip = u[[0, -1]]
    y_qp, _ = tracker().constrain(target, grip)
    y_pr, _ = tracker(constraint_solver="projection").constrain(target, grip)
    assert errors(y_qp, y_pr).max() < 0.01
    cost = [((y - target) ** 2).sum() for y in (y_qp, y_pr)]
    assert cost[0] <= cost[1] + 1e-6


def test_nodes_stay_outside_known_obstacles():
    box = (np.array([[0.5, 0.0, 0.66]]), np.array([[0.1, 0.1, 0.05]]))  # just under the line
    tr = CDCPDTracker(TEMPLATE, CDCPDConfig(), rope_radius_m=0.01, obstacles=box)
    tr.reset(LINE)
    sagging = LINE.copy()
    sagging[8:17, 2] -= 0.03  # the points say: into the box
    res = tr.step(dense(sagging), LINE[[0, -1]])
    d, _ = tr.sdf(res.nodes)
    assert d.min() >= 0.01 - 1e-4


# ----------------------------------------------------------------------------- failure modes


def _started() -> CDCPDTracker:
    tr = tracker(edge_slack=0.02)  # slack: the moved pins need not drag the taut line
    tr.reset(LINE)
    return tr


def _grip_moved() -> np.ndarray:
    return LINE[[0, -1]] + np.array([0.0, 0.0, 0.01])


@pytest.mark.parametrize(
    ("points", "kw", "event"),
    [
        (np.zeros((0, 3)), {}, "empty"),
        (dense(LINE)[:2], {}, "empty"),
        (np.where(np.arange(len(dense(LINE)))[:, None] == 5, np.nan, dense(LINE)), {}, "nan"),
        (np.where(np.arange(len(dense(LINE)))[:, None] == 5, np.inf, dense(LINE)), {}, "nan"),
        (dense(LINE + 0.05), {"max_iterations": 1}, "not_converged"),
    ],
)
def test_bad_frames_keep_the_last_estimate(points, kw, event):
    tr = tracker(edge_slack=0.02, **kw)  # slack: the moved pins need not drag the taut line
    tr.reset(LINE)
    res = tr.step(points, _grip_moved())
    assert res.event == event
    np.testing.assert_allclose(res.nodes[[0, -1]], _grip_moved(), atol=1e-6)  # pins still hold
    np.testing.assert_allclose(res.nodes[5:20], LINE[5:20], atol=1e-6)  # the rest is kept
    assert np.isfinite(res.nodes).all()


def test_failed_cpd_keeps_the_last_estimate(monkeypatch):
    tr = _started()
    monkeypatch.setattr(tr, "cpd", lambda x, y, pi=None, y_pred=None: (None, 3, float("nan"), False))
    res = tr.step(dense(LINE + 0.05), _grip_moved())
    assert res.event == "fail"
    np.testing.assert_allclose(res.nodes[5:20], LINE[5:20], atol=1e-6)


def test_singular_or_non_finite_cpd_reports_fail(monkeypatch):
    tr = _started()
    monkeypatch.setattr(np.linalg, "solve", lambda a, b: np.full_like(b, np.nan))
    t, _, _, _ = tr.cpd(voxel_downsample(dense(LINE), 0.02), LINE)
    assert t is None

    def singular(a, b):
        raise np.linalg.LinAlgError("singular")

    monkeypatch.setattr(np.linalg, "solve", singular)
    assert tr.cpd(voxel_downsample(dense(LINE), 0.02), LINE)[0] is None


def test_failed_qp_falls_back_to_the_projection(monkeypatch):
    tr = _started()
    monkeypatch.setattr(tr, "solve_qp", lambda *a: None)
    res = tr.step(dense(LINE), LINE[[0, -1]])
    assert res.event == "ok" and res.constraint_fallback


# ----------------------------------------------------------------------------- the estimator


def _camera() -> Camera:
    """Looks along world +x from x = -0.5 (image u: world -y, v: world -z)."""
    rot = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    ext = np.eye(4)
    ext[:3, :3] = rot
    ext[:3, 3] = -rot @ np.array([-0.5, 0.0, 0.7])
    return Camera(np.array([[400.0, 0, 160], [0, 400.0, 120], [0, 0, 1]]), ext, 320, 240)


def render(cam: Camera, nodes: np.ndarray, radius: float = 0.01) -> Frame:
    """A depth frame of the rope (the capsule surfaces' camera-facing points, z-buffered)."""
    axis_pts = dense(nodes, per_edge=40, noise=0.0)
    ang = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    ring = np.stack([np.zeros_like(ang), np.cos(ang), np.sin(ang)], 1)  # around x, then any
    pts = []
    for r in ring:
        for q in (r, np.roll(r, 1), np.roll(r, 2)):
            pts.append(axis_pts + radius * q)
    pts = np.concatenate(pts)
    u, v, z = cam.project(pts)
    depth = np.full((cam.height, cam.width), np.inf)
    ui, vi = u.astype(int), v.astype(int)
    ok = (ui >= 0) & (ui < cam.width) & (vi >= 0) & (vi < cam.height) & (z > 0)
    np.minimum.at(depth, (vi[ok], ui[ok]), z[ok])
    return Frame(depth=depth, mask=np.isfinite(depth), camera=cam)


def _binding() -> SimpleNamespace:
    rc = SimpleNamespace(n_links=M, link_length_m=LINK, rope_radius_m=0.01)
    return SimpleNamespace(object_model=rc)


def test_estimator_is_registered_and_tracks_from_frames():
    assert "cdcpd" in ESTIMATORS
    est = make_estimator("cdcpd", SimpleNamespace(cdcpd=RopeTrackingConfig()), _binding())
    assert isinstance(est, CDCPDEstimator)
    cam = _camera()
    truth0 = u_shape()
    grip0 = truth0[[0, -1]] + np.array([[0.0, 0.0, 0.02], [0.0, 0.0, 0.02]])
    obs0 = np.concatenate([truth0.ravel(), grip0.ravel()])
    x = est.reset(obs0, Sensors(render(cam, truth0), {"tools": grip0}))
    np.testing.assert_allclose(x, obs0)
    truth = truth0 + np.array([0.0, 0.02, 0.02])
    grip = grip0 + np.array([0.0, 0.02, 0.02])
    assert not est.reads_true_state  # after reset it reads the sensors only
    for _ in range(2):
        x = est.update(Sensors(render(cam, truth), {"tools": grip}))
    assert x.shape == (3 * M + 6,)
    np.testing.assert_allclose(x[3 * M:], grip.ravel())
    e = errors(x[: 3 * M].reshape(M, 3), truth)
    assert e.mean() < 0.01, e
    d = est.diagnostics
    assert d["event"] == "ok" and d["n_points"] > 10 and d["iterations"] >= 1
    assert all(np.isscalar(v) for v in d.values())
    # an empty frame: kept, counted, and the ends follow the grippers
    empty = Frame(np.full((240, 320), np.inf), np.zeros((240, 320), bool), cam)
    x2 = est.update(Sensors(empty, {"tools": grip + 0.01}))
    assert est.diagnostics["event"] == "empty" and est.diagnostics["n_empty"] == 1
    np.testing.assert_allclose(x2[3 * M:], (grip + 0.01).ravel())
    assert np.isfinite(x2).all()


def test_surface_offset_removes_the_depth_bias():
    """Points on the camera-facing surface pull a plain fit ~0.8 radius towards the camera."""
    cam = _camera()
    truth = u_shape()  # slack: a taut line would be held on the pins' line by the edges
    grip = truth[[0, -1]]
    bias = {}
    for ratio in (0.0, np.pi / 4):
        cfg = RopeTrackingConfig(tracker=CDCPDConfig(surface_offset_ratio=ratio), pin_radius_m=0.0)
        est = CDCPDEstimator(M, LINK, 0.01, cfg)
        obs = np.concatenate([truth.ravel(), grip.ravel()])
        est.reset(obs, Sensors(None, {"tools": grip}))
        for _ in range(3):
            x = est.update(Sensors(render(cam, truth), {"tools": grip}))
        bias[ratio] = (x[: 3 * M].reshape(M, 3) - truth)[3:-3, 0].mean()  # camera looks along +x
    assert bias[0.0] < -0.003  # in front of the centre line
    assert abs(bias[np.pi / 4]) < 0.5 * abs(bias[0.0])


def test_tracker_settings_are_a_section_of_the_run_config():
    from online_gpis.config import to_dict
    from online_gpis.experiments.run import make_config

    cfg = make_config("rope", "gpis", 0, ["cdcpd.tracker.constraint_solver=projection",
                                          "cdcpd.pin_radius_m=0.01", "cdcpd.prediction=previous"])
    est = make_cdcpd_estimator(cfg, _binding())
    assert est.tracker.cfg.constraint_solver == "projection"
    assert est.tracker.cfg.pin_radius_m == 0.01 and est.cfg.prediction == "previous"
    recorded = to_dict(cfg)["cdcpd"]  # what config.json holds
    assert recorded["tracker"]["zeta"] == 3.0 and recorded["tracker"]["visibility_prior"] == "occlusion"
    assert recorded["prediction"] == "previous"
    with pytest.raises(ConfigError, match="visibility_prior"):
        make_config("rope", "gpis", 0, ["cdcpd.tracker.visibility_prior=depth"])
    with pytest.raises(ConfigError, match="unknown parameter"):
        make_config("rope", "gpis", 0, ["cdcpd.tracker.k_visibility=3"])


def test_tracker_imports_no_simulator():
    import subprocess

    code = ("import sys, online_gpis.tracking.cdcpd, online_gpis.tracking.rope_estimator; "
            "bad = [m for m in sys.modules if m.startswith(('mujoco', 'online_gpis.tasks'))]; "
            "assert not bad, bad")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


# ----------------------------------------------------------------------------- the real env


@pytest.mark.sim
def test_tracks_the_rope_env_for_a_scripted_lift():
    os.environ.setdefault("MUJOCO_GL", "egl")
    from online_gpis.tasks.rope.env import RopeEnv

    env = RopeEnv()
    try:
        rc = env.config
        est = make_cdcpd_estimator(SimpleNamespace(cdcpd=RopeTrackingConfig()),
                                   SimpleNamespace(object_model=env.config))
        obs, info = env.reset(seed=0)

        def sense(info: dict) -> Sensors:
            return Sensors(env.render_frame(), {"tools": info["grippers"]})

        est.reset(obs, sense(info))
        errs = []
        for _ in range(20):
            obs, _, _, _, info = env.step(np.array([0.0, 0.0, 0.01, 0.0, 0.0, 0.01]))
            x = est.update(sense(info))
            errs.append(errors(x[: 3 * rc.n_links].reshape(-1, 3), env.link_positions()))
        errs = np.array(errs)
        assert est.diagnostics["n_fail"] == 0 and est.diagnostics["n_empty"] == 0
        assert errs.mean() < 0.03 and errs.max() < 0.08, errs.mean(1)
    finally:
        env.close()


# ----------------------------------------------------------------------------- CDCPD2's two terms


def test_diminishing_rigidity_prediction():
    y = LINE.copy()
    both = np.array([[0.0, 0.0, 0.02], [0.0, 0.0, 0.02]])
    # a common translation of both grippers moves every node by it (the normalisation)
    np.testing.assert_allclose(diminishing_rigidity_prediction(y, TEMPLATE, (0, -1), both, 2.0) - y,
                               np.tile(both[0], (M, 1)), atol=1e-12)
    # one gripper: its node follows it (nearly fully), the far end nearly not, the middle halfway
    one = np.array([[0.0, 0.0, 0.02], [0.0, 0.0, 0.0]])
    dz = (diminishing_rigidity_prediction(y, TEMPLATE, (0, -1), one, 4.0) - y)[:, 2]
    far = np.exp(-4.0 * 0.96)
    assert dz[0] == pytest.approx(0.02 / (1 + far)) and dz[-1] == pytest.approx(0.02 * far / (1 + far))
    assert dz[12] == pytest.approx(0.01) and (np.diff(dz) < 0).all()
    still = diminishing_rigidity_prediction(y, TEMPLATE, (0, -1), np.zeros((2, 3)), 2.0)
    np.testing.assert_allclose(still, y)
    with pytest.raises(ValueError, match="rows for 2 pinned"):
        diminishing_rigidity_prediction(y, TEMPLATE, (0, -1), np.zeros((3, 3)), 2.0)


def test_prediction_term_pulls_the_fit_towards_the_prediction():
    """zeta -> large: T follows Y_pred; zeta 0 or no prediction: plain CPD."""
    y = LINE.copy()
    moved = LINE + np.array([0.0, 0.0, 0.03])
    x = voxel_downsample(dense(moved, noise=0.0), 0.02)
    plain, _, _, _ = tracker(zeta=0.0).cpd(x, y, None, y + 0.01)
    none, _, _, _ = tracker().cpd(x, y, None, None)
    np.testing.assert_allclose(plain, none)
    pred = y + np.array([0.05, 0.0, 0.0])  # a prediction the points disagree with
    strong, _, _, _ = tracker(zeta=1e6).cpd(x, y, None, pred)
    assert errors(strong, pred).max() < 2e-3
    mid, _, _, _ = tracker(zeta=3.0).cpd(x, y, None, pred)
    assert 0.005 < (mid - none)[:, 0].mean() < 0.05  # pulled part of the way


def test_occlusion_prior_marks_only_nodes_behind_an_observed_surface():
    cam = _camera()  # looks along +x from x = -0.5
    truth = u_shape()
    frame = render(cam, truth)
    exps = occlusion_exponent(frame, truth, 1e3)
    assert exps.max() == 0.0  # on the mask: nothing occluded
    # a node that moved off the rope's pixels, with nothing in front of it, is not occluded
    moved = truth + np.array([0.0, 0.05, 0.0])
    assert (occlusion_exponent(frame, moved, 1e3) == 0).all()
    # an occluder (a wall at x 0.2, in front of the rope at x 0.5) over the image's left half
    depth = frame.depth.copy()
    depth[:, :160] = 0.7  # 0.7 m along the optical axis: in front of the rope (1.0 m)
    mask = frame.mask.copy()
    mask[:, :160] = False
    hidden = Frame(depth, mask, cam)
    e = occlusion_exponent(hidden, truth, 1e3)
    u, _, _ = cam.project(truth)
    behind = u < 150  # well inside the occluded half
    assert (e[behind] > 10).all() and (e[u > 170] == 0).all()
    # nodes outside the image count as occluded (the cap)
    assert occlusion_exponent(frame, truth + np.array([0.0, 5.0, 0.0]), 1e3).min() == 50.0
    # in the tracker: the occluded nodes get a small prior, the visible ones share the rest
    tr = tracker()
    pi = tr.visibility_prior(frame.object_points(), truth, hidden)
    assert pi[behind].max() < 1e-3 and pi.mean() == pytest.approx(1.0)
    assert (tr.visibility_prior(frame.object_points(), truth, None) == 1).all()  # no frame: uniform
