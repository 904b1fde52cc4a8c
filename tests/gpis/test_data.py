"""D_max removal: hand-computed expectations."""

import pytest
import torch

from online_gpis.gpis.data import GPISData


def test_removes_labels_closest_to_the_mean():
    d = GPISData(capacity=4)
    d.add(torch.zeros(3, 3), torch.tensor([1.0, -1.0, 0.5]))
    # adding two more -> 5 points, mean label = (1 - 1 + 0.5 + 0.9 + 0) / 5 = 0.28
    d.add(torch.ones(2, 3), torch.tensor([0.9, 0.0], dtype=torch.float64))
    # |y - 0.28| = 0.72, 1.28, 0.22, 0.62, 0.28 -> the 0.5 (index 2) goes
    assert len(d) == 4
    assert d.labels.tolist() == [1.0, -1.0, 0.9, 0.0]
    assert d.n_removed == 1


def test_removal_of_several_and_ties_break_by_age():
    d = GPISData(capacity=3)
    d.add(torch.rand(2, 3), torch.tensor([0.0, 0.0]))
    d.add(torch.rand(3, 3), torch.tensor([0.0, 1.0, -1.0]))
    # mean 0 -> three zeros tie at deviation 0; the two oldest go (stamps 0, 1)
    assert sorted(d.stamps.tolist()) == [2, 3, 4]
    assert d.labels.tolist() == [0.0, 1.0, -1.0]


def test_deterministic():
    gen = torch.Generator().manual_seed(0)
    pts, lab = torch.rand(50, 3, generator=gen), torch.rand(50, generator=gen)
    a, b = GPISData(20), GPISData(20)
    for i in range(0, 50, 7):
        a.add(pts[i : i + 7], lab[i : i + 7])
        b.add(pts[i : i + 7], lab[i : i + 7])
    assert torch.equal(a.points, b.points) and torch.equal(a.labels, b.labels)


def test_pinned_points_are_kept():
    d = GPISData(capacity=2)
    d.add(torch.zeros(1, 3), torch.tensor([0.5]), pinned=True)
    d.add(torch.ones(3, 3), torch.tensor([0.5, 1.0, -1.0]))
    assert len(d) == 2 and bool(d.pinned[0]) and d.labels[0] == 0.5
    with pytest.raises(ValueError, match="pin"):
        d.add(torch.ones(2, 3), torch.ones(2), pinned=True)
    assert len(d) == 2


def test_bad_capacity():
    with pytest.raises(ValueError, match="capacity"):
        GPISData(0)
