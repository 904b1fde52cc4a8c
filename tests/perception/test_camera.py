"""The pinhole camera, its frames and the sensing channel (``online_gpis.perception``)."""

import numpy as np
import pytest

from online_gpis.perception import Camera, Frame, Sensors, look_at_camera


def test_projection_by_hand(down_camera):
    cam = down_camera
    u, v, z = cam.project(np.array([[0.0, 0.0, 0.0], [0.2, 0.1, 1.0]]))
    # first: straight below -> image centre at depth 2
    np.testing.assert_allclose([u[0], v[0], z[0]], [50, 40, 2])
    # second: camera coords (0.2, -0.1, 1.0) -> u = 100*0.2+50 = 70, v = -10 + 40 = 30
    np.testing.assert_allclose([u[1], v[1], z[1]], [70, 30, 1])


def test_camera_validation():
    k = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    e = np.eye(4)
    with pytest.raises(ValueError, match="3x3"):
        Camera(np.eye(4), e, 10, 10)
    with pytest.raises(ValueError, match="fx, fy > 0"):
        Camera(np.diag([-1.0, 1.0, 1.0]), e, 10, 10)
    with pytest.raises(ValueError, match=r"\[0,0,1\]"):
        Camera(np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 1.0, 1.0]]), e, 10, 10)
    with pytest.raises(ValueError, match="4x4"):
        Camera(k, np.eye(3), 10, 10)
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ValueError, match="rotation"):
        Camera(k, bad, 10, 10)
    bad = np.eye(4)
    bad[3, 0] = 1.0
    with pytest.raises(ValueError, match="last row"):
        Camera(k, bad, 10, 10)
    with pytest.raises(ValueError, match="NaN"):
        Camera(np.full((3, 3), np.nan), e, 10, 10)


def test_unproject_inverts_project(down_camera):
    cam = down_camera
    p = np.array([[0.1, -0.2, 0.3], [-0.4, 0.25, 1.2], [0.0, 0.0, 0.0]])
    u, v, z = cam.project(p)
    np.testing.assert_allclose(cam.unproject(u, v, z), p, atol=1e-12)


def test_origin_is_the_camera_centre(down_camera):
    np.testing.assert_allclose(down_camera.origin, [0.0, 0.0, 2.0], atol=1e-15)
    cam = look_at_camera(np.array([1.0, -2.0, 0.5]), np.array([0.0, 0.0, 0.3]), 45.0, 64, 48)
    np.testing.assert_allclose(cam.origin, [1.0, -2.0, 0.5], atol=1e-12)


def test_back_projection_inverts_a_rendered_depth_image(down_camera):
    """Every pixel of a flat floor 2 m below the camera lands on z = 0, at its pixel centre; the
    mask keeps a subset; non-finite or non-positive pixels are skipped."""
    cam = down_camera
    depth = np.full((80, 100), 2.0)
    depth[0, 0], depth[0, 1], depth[0, 2] = np.inf, np.nan, 0.0
    pts = cam.back_project(depth)
    assert pts.shape == (80 * 100 - 3, 3)
    np.testing.assert_allclose(pts[:, 2], 0.0, atol=1e-12)
    u, v, z = cam.project(pts)
    np.testing.assert_allclose(u % 1.0, 0.5, atol=1e-9)
    np.testing.assert_allclose(v % 1.0, 0.5, atol=1e-9)
    # the same points by the ray form: K^-1 [u + 0.5, v + 0.5, 1] z, then camera -> world
    vv, uu = np.nonzero(np.isfinite(depth) & (depth > 0))
    rays = np.stack([uu + 0.5, vv + 0.5, np.ones_like(uu, dtype=float)], 1) @ np.linalg.inv(cam.intrinsics).T
    r, t = cam.extrinsics[:3, :3], cam.extrinsics[:3, 3]
    np.testing.assert_allclose(pts, (rays * depth[vv, uu][:, None] - t) @ r, atol=1e-12)
    mask = np.zeros((80, 100), bool)
    mask[40, 50] = mask[0, 0] = True  # (0, 0) has no depth
    np.testing.assert_allclose(cam.back_project(depth, mask), [[0.01, -0.01, 0.0]], atol=1e-12)
    with pytest.raises(ValueError, match="does not match the camera"):
        cam.back_project(np.ones((10, 10)))
    with pytest.raises(ValueError, match="mask shape"):
        cam.back_project(depth, np.ones((10, 10), bool))


def test_look_at_camera_sees_its_target_at_the_image_centre():
    cam = look_at_camera(np.array([1.5, 0.0, 1.0]), np.array([0.0, 0.0, 0.5]), 60.0, 320, 240)
    u, v, z = cam.project(np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.8], [0.0, 0.3, 0.5]]))
    np.testing.assert_allclose([u[0], v[0]], [160.0, 120.0], atol=1e-9)
    assert z[0] == pytest.approx(np.hypot(1.5, 0.5))
    assert v[1] < v[0]  # world up is image up (v points down)
    assert u[2] > u[0]  # looking along -x with z up, world +y is to the right
    assert cam.intrinsics[1, 1] == pytest.approx(120.0 / np.tan(np.radians(30.0)))
    with pytest.raises(ValueError, match="must differ"):
        look_at_camera(np.zeros(3), np.zeros(3), 60.0, 32, 24)
    with pytest.raises(ValueError, match="straight up or down"):
        look_at_camera(np.zeros(3), np.array([0.0, 0.0, -1.0]), 60.0, 32, 24)


def test_frame_object_points_are_the_masked_pixels(down_camera):
    cam = down_camera
    depth = np.full((80, 100), 2.0)
    mask = np.zeros((80, 100), bool)
    mask[40, 50] = True
    frame = Frame(depth, mask, cam)
    np.testing.assert_allclose(frame.object_points(), [[0.01, -0.01, 0.0]], atol=1e-12)
    with pytest.raises(ValueError, match="must match the camera"):
        Frame(np.ones((10, 10)), np.ones((10, 10), bool), cam)


def test_sensors_hold_a_frame_and_read_only_proprioception():
    tools = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    s = Sensors(None, {"tools": tools})
    tools[0, 0] = 9.0  # the reading is a copy
    assert s.reading("tools")[0, 0] == 0.1 and s.frame is None
    with pytest.raises(ValueError, match="read-only"):
        s.reading("tools")[0, 0] = 1.0
    with pytest.raises(KeyError, match="declares \\['tools'\\]"):
        s.reading("joints")
    with pytest.raises(ValueError, match="'tools' contains NaN"):
        Sensors(None, {"tools": np.full((2, 3), np.nan)})
    with pytest.raises(TypeError, match="must be a Frame"):
        Sensors(np.zeros((3, 3)))
    assert dict(Sensors().proprioception) == {}
