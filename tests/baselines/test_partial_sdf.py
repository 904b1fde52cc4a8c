"""The partial-view SDF: signs and distances on a known cloud, and its collision cost."""

import numpy as np
import pytest
import torch

from online_gpis.baselines.partial_sdf import VoxelSDF


def _box_cloud(lo, hi, step=0.005):
    """Points on the surface of an axis-aligned box."""
    axes = [np.arange(a, b + 1e-9, step) for a, b in zip(lo, hi, strict=True)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    on = np.isclose(g, lo).any(1) | np.isclose(g, hi).any(1)
    return g[on]


def test_sdf_of_a_box_surface():
    cloud = _box_cloud((0.0, 0.0, 0.0), (0.2, 0.2, 0.2))
    sdf = VoxelSDF(cloud, 0.01, bounds=((-0.3, -0.3, -0.3), (0.5, 0.5, 0.5)))
    q = torch.tensor([[0.1, 0.1, 0.45], [0.1, 0.1, 0.35], [0.1, 0.1, 0.2], [0.6, 0.0, 0.0]],
                     dtype=torch.float64)
    v = sdf(q)
    assert v[0] == pytest.approx(0.25, abs=0.015) and v[1] == pytest.approx(0.15, abs=0.015)
    assert v[2] <= 0.005  # on the surface
    assert torch.isinf(v[3])  # outside the grid: far
    # batched equals looped, any leading shape
    q2 = q[:3].reshape(3, 1, 3).expand(3, 4, 3)
    assert torch.allclose(sdf(q2)[:, 0], v[:3])


def test_sdf_errors_name_the_problem():
    with pytest.raises(ValueError, match="point cloud is empty"):
        VoxelSDF(np.zeros((0, 3)), 0.01)
    with pytest.raises(ValueError, match="voxel_size"):
        VoxelSDF(np.zeros((3, 3)), 0.0)
    with pytest.raises(ValueError, match="inside the SDF bounds"):
        VoxelSDF(np.ones((3, 3)) * 5, 0.01, bounds=((0, 0, 0), (1, 1, 1)))
