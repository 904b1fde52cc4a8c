"""The fixed camera as a pinhole :class:`~online_gpis.gpis.labels.Camera`, and depth back-projection.

MuJoCo cameras look along their -z axis with +y up in the image; the pinhole convention used by
the labels looks along +z with +x to the right (u) and +y down (v). MuJoCo's depth renders hold
the distance along the optical axis, the pinhole ``z``.
"""

from __future__ import annotations

import math

import numpy as np

from online_gpis.gpis.labels import Camera


def look_at_camera(pos: np.ndarray, target: np.ndarray, fovy_deg: float, width: int,
                   height: int) -> Camera:
    """Pinhole camera at ``pos`` (3,) looking at ``target`` (3,), world z up, square pixels.

    ``fovy_deg`` is the vertical field of view (MuJoCo's ``fovy``). The principal point is the
    image centre; pixel ``(u, v)`` covers ``[u, u + 1) x [v, v + 1)``.
    """
    pos = np.asarray(pos, dtype=np.float64)
    f = np.asarray(target, dtype=np.float64) - pos
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    down = np.cross(f, x)  # image +v
    rot = np.stack([x, down, f])  # (3, 3) rows: camera axes in world = world -> camera rotation
    ext = np.eye(4)
    ext[:3, :3] = rot
    ext[:3, 3] = -rot @ pos
    focal = (height / 2) / math.tan(math.radians(fovy_deg) / 2)
    k = np.array([[focal, 0.0, width / 2], [0.0, focal, height / 2], [0.0, 0.0, 1.0]])
    return Camera(k, ext, int(width), int(height))


def back_project(camera: Camera, depth: np.ndarray) -> np.ndarray:
    """World points (P, 3) of the finite, positive pixels of ``depth`` (H, W), at pixel centres."""
    depth = np.asarray(depth, dtype=np.float64)
    assert depth.shape == (camera.height, camera.width), depth.shape
    v, u = np.nonzero(np.isfinite(depth) & (depth > 0))
    z = depth[v, u]
    pix = np.stack([u + 0.5, v + 0.5, np.ones_like(z)], axis=1)  # (P, 3)
    rays = pix @ np.linalg.inv(camera.intrinsics).T  # (P, 3) with ray z = 1
    pc = rays * z[:, None]  # (P, 3) camera frame
    rot, t = camera.extrinsics[:3, :3], camera.extrinsics[:3, 3]
    return (pc - t) @ rot  # (P, 3) world: R^T (p - t)
