"""D_max removal: hand-computed expectations; whole-batch validation (nothing stored on error)."""

import numpy as np
import pytest
import torch

from online_gpis.gpis.data import LABEL_LIMIT, POINT_LIMIT_M, GPISData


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


def test_capacity_must_be_an_integer():
    with pytest.raises(ValueError, match="integer >= 1, got 2.5"):
        GPISData(2.5)
    with pytest.raises(ValueError, match="integer"):
        GPISData(True)
    assert GPISData(np.int64(3)).capacity == 3


@pytest.mark.parametrize(
    ("points", "labels", "match"),
    [
        ([[1e10, 0.0, 0.0]], [1.0], r"point 1 \[10000000000.0, 0.0, 0.0\] lies outside \|x\| <= 1000 m"),
        ([[0.0, 0.0, -1e154]], [1.0], "outside"),
        ([[0.0, 0.0, 0.0], [0.0, 1001.0, 0.0]], [1.0, 1.0], r"point 2 .* \(1 such points"),
        ([[0.0, 0.0, 0.0]], [1e4], r"label 1 = 10000 lies outside \[-1000, 1000\]"),
        ([[0.0, float("nan"), 0.0]], [1.0], "NaN or infinite"),
    ],
)
def test_batch_checked_whole_before_anything_is_stored(points, labels, match):
    d = GPISData(10)
    d.add(torch.rand(3, 3), torch.tensor([1.0, -1.0, 0.0]))
    state = {k: v.clone() for k, v in d.state_dict().items()}
    pts = torch.tensor([[0.1, 0.1, 0.1]] + points, dtype=torch.float64)  # a good point first
    lab = torch.tensor([0.5] + labels, dtype=torch.float64)
    with pytest.raises(ValueError, match="^add: .*" + match):
        d.add(pts, lab)
    with pytest.raises(ValueError, match="^update: "):
        d.add(pts, lab, what="update")
    assert all(torch.equal(state[k], v) for k, v in d.state_dict().items())
    d.add(torch.tensor([[POINT_LIMIT_M, -POINT_LIMIT_M, 0.0]]), torch.tensor([LABEL_LIMIT]))  # edges
    assert len(d) == 4
    assert d.stamps.tolist() == [0, 1, 2, 3]  # the refused batches used up no insertion stamps


def test_snapshot_restore():
    d = GPISData(3)
    d.add(torch.rand(2, 3), torch.tensor([0.0, 1.0]))
    snap, before = d.snapshot(), {k: v.clone() for k, v in d.state_dict().items()}
    d.add(torch.rand(3, 3), torch.tensor([0.0, 1.0, -1.0]))
    d.restore(snap)
    assert all(torch.equal(before[k], v) for k, v in d.state_dict().items())
    assert d.n_removed == 0
    d.add(torch.rand(1, 3), torch.tensor([0.5]))
    assert d.stamps.tolist() == [0, 1, 2]  # ages count on from the snapshot


def test_gpis_update_refuses_extreme_points_and_stays_usable():
    from online_gpis.gpis.model import GPIS, GPISConfig

    g = GPIS(GPISConfig())
    gen = torch.Generator().manual_seed(0)
    g.seed_goals(torch.tensor([[0.0, 0.2, 0.1]], dtype=torch.float64))
    g.update(torch.rand(6, 3, generator=gen, dtype=torch.float64) * 0.3,
             torch.rand(6, generator=gen, dtype=torch.float64) * 2 - 1)
    q = torch.rand(5, 3, generator=gen, dtype=torch.float64) * 0.3
    before = g.posterior(q, var="all")
    for r in (1e10, 1e154):
        with pytest.raises(ValueError, match="^update: point 0"):
            g.update(torch.tensor([[r, 0.0, 0.0]], dtype=torch.float64), torch.ones(1, dtype=torch.float64))
    assert len(g) == 7
    after = g.posterior(q, var="all")
    assert torch.equal(before.mean, after.mean) and torch.equal(before.var, after.var)
