"""A pinhole camera: projection, back-projection, its centre, and a look-at constructor.

Conventions: the camera looks along its +z axis, image u to the right (+x) and v down (+y);
pixel ``(u, v)`` covers ``[u, u + 1) x [v, v + 1)``, so its centre is at ``(u + 0.5, v + 0.5)``;
depth is the distance along the optical axis (the pinhole ``z``, what MuJoCo's and most RGB-D
sensors' depth images hold).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    Attributes:
        intrinsics: (3, 3) matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] in pixels.
        extrinsics: (4, 4) world-to-camera transform [R t; 0 1]; camera looks along +z, image u
            to the right (+x), v down (+y).
        width, height: image size in pixels.
    """

    intrinsics: np.ndarray
    extrinsics: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        k = np.asarray(self.intrinsics, dtype=np.float64)
        e = np.asarray(self.extrinsics, dtype=np.float64)
        if k.shape != (3, 3):
            raise ValueError(f"camera intrinsics must be 3x3, got shape {k.shape}")
        if not np.isfinite(k).all():
            raise ValueError("camera intrinsics contain NaN or infinite values")
        if k[0, 0] <= 0 or k[1, 1] <= 0:
            raise ValueError(f"camera intrinsics need fx, fy > 0, got fx={k[0, 0]}, fy={k[1, 1]}")
        if not np.allclose(k[2], [0.0, 0.0, 1.0]) or k[1, 0] != 0:
            raise ValueError(f"camera intrinsics must have rows [.,.,.],[0,.,.],[0,0,1]; got\n{k}")
        if e.shape != (4, 4):
            raise ValueError(f"camera extrinsics must be 4x4, got shape {e.shape}")
        if not np.isfinite(e).all():
            raise ValueError("camera extrinsics contain NaN or infinite values")
        if not np.allclose(e[3], [0.0, 0.0, 0.0, 1.0]):
            raise ValueError(f"camera extrinsics last row must be [0, 0, 0, 1], got {e[3]}")
        r = e[:3, :3]
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or not np.isclose(
            np.linalg.det(r), 1.0, atol=1e-6
        ):
            raise ValueError("camera extrinsics rotation is not a proper rotation (R R^T != I)")
        if int(self.width) < 1 or int(self.height) < 1:
            raise ValueError(f"camera image size must be positive, got {self.width}x{self.height}")
        object.__setattr__(self, "intrinsics", k)
        object.__setattr__(self, "extrinsics", e)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Project world points (n, 3) -> pixel columns u (n,), rows v (n,), depths z (n,)."""
        p = np.asarray(points, dtype=np.float64)
        pc = p @ self.extrinsics[:3, :3].T + self.extrinsics[:3, 3]
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uvw = pc @ self.intrinsics.T
            u = uvw[:, 0] / z
            v = uvw[:, 1] / z
        return u, v, z

    def unproject(self, u: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Pixel coordinates u (n,), v (n,) (continuous, pixel centres at +0.5) and depths z (n,)
        -> world points (n, 3); the inverse of :meth:`project`."""
        u, v, z = (np.asarray(a, dtype=np.float64).reshape(-1) for a in (u, v, z))
        k = self.intrinsics
        y = (v - k[1, 2]) / k[1, 1]
        x = (u - k[0, 2] - k[0, 1] * y) / k[0, 0]
        pc = np.stack([x * z, y * z, z], -1)  # camera frame
        r, t = self.extrinsics[:3, :3], self.extrinsics[:3, 3]
        return (pc - t) @ r  # R^T (pc - t)

    @property
    def origin(self) -> np.ndarray:
        """The camera centre (3,) in world coordinates: ``-R^T t``."""
        return -self.extrinsics[:3, :3].T @ self.extrinsics[:3, 3]

    def back_project(self, depth: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """World points (P, 3) of a depth image (H, W) at the pixel centres: every pixel with a
        finite, positive depth (and ``mask`` (H, W) bool, where given), row by row."""
        depth = np.asarray(depth, dtype=np.float64)
        if depth.shape != (self.height, self.width):
            raise ValueError(
                f"depth image shape {depth.shape} does not match the camera ({self.height}, {self.width})"
            )
        keep = np.isfinite(depth) & (depth > 0)
        if mask is not None:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != depth.shape:
                raise ValueError(f"mask shape {mask.shape} does not match the depth image {depth.shape}")
            keep &= mask
        v, u = np.nonzero(keep)
        return self.unproject(u + 0.5, v + 0.5, depth[v, u])


def look_at_camera(pos: np.ndarray, target: np.ndarray, fovy_deg: float, width: int,
                   height: int) -> Camera:
    """A pinhole camera at ``pos`` (3,) looking at ``target`` (3,), world z up, square pixels.

    ``fovy_deg`` is the vertical field of view (MuJoCo's ``fovy``). The principal point is the
    image centre; pixel ``(u, v)`` covers ``[u, u + 1) x [v, v + 1)``. The image's u axis is the
    horizontal right of the viewing direction and v points down.
    """
    pos = np.asarray(pos, dtype=np.float64)
    f = np.asarray(target, dtype=np.float64) - pos
    if not (np.isfinite(f).all() and np.linalg.norm(f) > 0):
        raise ValueError(f"camera target {target} must differ from its position {pos}")
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("a look-at camera cannot look straight up or down (world z is its up)")
    x /= np.linalg.norm(x)
    down = np.cross(f, x)  # image +v
    rot = np.stack([x, down, f])  # rows: the camera's axes in the world = world -> camera rotation
    ext = np.eye(4)
    ext[:3, :3] = rot
    ext[:3, 3] = -rot @ pos
    focal = (height / 2) / math.tan(math.radians(fovy_deg) / 2)
    k = np.array([[focal, 0.0, width / 2], [0.0, focal, height / 2], [0.0, 0.0, 1.0]])
    return Camera(k, ext, int(width), int(height))
