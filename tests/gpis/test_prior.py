"""Voxel and constant priors: hand-computed expectations."""

import numpy as np
import pytest
import torch

from online_gpis.gpis.prior import ConstantPrior, VoxelGridPrior


def test_voxel_grid_from_cloud():
    cloud = np.array([[0.05, 0.05, 0.05], [0.25, 0.15, 0.05]])
    p = VoxelGridPrior.from_point_cloud(cloud, 0.1, bounds=((0, 0, 0), (0.3, 0.3, 0.3)))
    assert tuple(p.values.shape) == (3, 3, 3)
    assert p.values[0, 0, 0] == -1 and p.values[2, 1, 0] == -1
    assert (p.values == -1).sum() == 2
    q = torch.tensor(
        [[0.01, 0.09, 0.02], [0.21, 0.11, 0.09], [0.15, 0.15, 0.15], [1.0, 0.0, 0.0], [-0.01, 0, 0]]
    )
    assert p(q).tolist() == [-1.0, -1.0, 1.0, 1.0, 1.0]
    assert p(q.reshape(5, 1, 3)).shape == (5, 1)


def test_voxel_free_and_outside_values():
    p = VoxelGridPrior.from_point_cloud(
        np.array([[0.0, 0.0, 0.0]]), 0.1, free_value=0.5, outside_value=0.2
    )
    # default bounds: cloud bbox padded by one voxel -> [-0.1, 0.1]^3, 2 voxels per axis
    assert tuple(p.values.shape) == (2, 2, 2)
    q = torch.tensor([[0.01, 0.01, 0.01], [-0.05, -0.05, -0.05], [3.0, 0, 0]], dtype=torch.float64)
    assert p(q).tolist() == [-1.0, 0.5, 0.2]


def test_voxel_errors():
    with pytest.raises(ValueError, match="empty"):
        VoxelGridPrior.from_point_cloud(np.zeros((0, 3)), 0.1)
    with pytest.raises(ValueError, match="NaN"):
        VoxelGridPrior.from_point_cloud(np.array([[np.nan, 0, 0]]), 0.1)
    with pytest.raises(ValueError, match="voxel_size"):
        VoxelGridPrior.from_point_cloud(np.zeros((1, 3)), 0.0)
    with pytest.raises(ValueError, match=r"\(P, 3\)"):
        VoxelGridPrior.from_point_cloud(np.zeros((4, 2)), 0.1)


def test_constant():
    assert ConstantPrior(0.3)(torch.zeros(2, 4, 3)).shape == (2, 4)
    with pytest.raises(ValueError):
        ConstantPrior(float("nan"))
