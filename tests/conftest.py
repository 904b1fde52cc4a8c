"""Shared test fixtures."""

import numpy as np
import pytest

from online_gpis.perception import Camera


@pytest.fixture
def down_camera() -> Camera:
    """A camera at (0, 0, 2) looking straight down (-z world); image 100 x 80, f = 100 px,
    principal point (50, 40): world (x, y) maps to camera (x, -y)."""
    k = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    r = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # world -> camera
    e = np.eye(4)
    e[:3, :3] = r
    e[:3, 3] = -r @ np.array([0.0, 0.0, 2.0])
    return Camera(k, e, width=100, height=80)
