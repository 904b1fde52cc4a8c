"""Each cost term on hand-made rollouts."""

import functools
import math

import pytest
import torch

from online_gpis.control.costs import _eq5_lib, collision_cost, exploration_cost, goal_cost, obstacle_cost

_obstacle_cost = obstacle_cost


def _traj(points):
    # (T+1, 3) -> (1, T+1, 1, 3)
    return torch.tensor(points, dtype=torch.float64).reshape(1, -1, 1, 3)


def test_goal_cost_distance_and_eta_bonus():
    traj = _traj([[0, 0, 0], [0.5, 0, 0], [0.99, 0, 0]])
    goals = torch.tensor([[1.0, 0, 0]], dtype=torch.float64)
    c = goal_cost(traj, goals, torch.tensor([0]), r_g=0.02, eta=1.0)
    # t=1: d = 0.5; t=2: d = 0.01 < r_g -> 0.01 - 1
    assert math.isclose(float(c), 0.5 + 0.01 - 1.0, rel_tol=1e-9)
    c0 = goal_cost(traj, goals, torch.tensor([0]), r_g=0.02, eta=0.0)
    assert math.isclose(float(c0), 0.51, rel_tol=1e-9)
    # x_0 is not charged
    assert math.isclose(float(goal_cost(traj[:, :1], goals, torch.tensor([0]), 0.02, 1.0)), 0.0)


def test_goal_cost_bonus_needs_all_goal_components():
    traj = torch.zeros(1, 2, 2, 3, dtype=torch.float64)
    traj[0, 1, 1] = torch.tensor([1.0, 0, 0])
    goals = torch.tensor([[0.0, 0, 0], [0.0, 0, 0]], dtype=torch.float64)
    c = goal_cost(traj, goals, torch.tensor([0, 1]), r_g=0.1, eta=5.0)
    assert math.isclose(float(c), 1.0)  # component 1 is 1 m away: no bonus


@pytest.mark.parametrize("compiled", [False, True])
def test_obstacle_cost_align_and_inverse_square(compiled: bool):
    obstacle_cost = functools.partial(_obstacle_cost, compiled=compiled)
    o = torch.tensor([[1.0, 0, 0]], dtype=torch.float64)
    grad = torch.tensor([[-1.0, 0, 0]], dtype=torch.float64)  # GPIS grows toward -x: inside is +x
    toward = _traj([[0, 0, 0], [0.5, 0, 0]])  # moving +x, into the obstacle; d = 0.5
    away = _traj([[0, 0, 0], [-0.5, 0, 0]])
    side = _traj([[0, 0, 0], [0.0, 0.5, 0]])
    diag = _traj([[0, 0, 0], [0.5, 0.5, 0]])
    assert math.isclose(float(obstacle_cost(toward, o, grad)), 1 / 0.25, rel_tol=1e-9)
    assert float(obstacle_cost(away, o, grad)) == 0.0
    assert abs(float(obstacle_cost(side, o, grad))) < 1e-12
    d2 = 0.5**2 + 0.5**2
    assert math.isclose(float(obstacle_cost(diag, o, grad)), math.cos(math.pi / 4) / d2, rel_tol=1e-9)
    # normalised by |O|: two copies of the same point give the same cost
    two = obstacle_cost(toward, o.repeat(2, 1), grad.repeat(2, 1))
    assert math.isclose(float(two), 4.0, rel_tol=1e-9)
    empty = torch.zeros(0, 3, dtype=torch.float64)
    assert float(obstacle_cost(toward, empty, empty)) == 0.0
    for shape in [(0, 2, 1, 3), (3, 1, 1, 3), (3, 2, 0, 3)]:  # no rollouts / steps / components
        assert torch.equal(obstacle_cost(torch.zeros(shape, dtype=torch.float64), o, grad),
                           torch.zeros(shape[0], dtype=torch.float64))


@pytest.mark.skipif(_eq5_lib() is None, reason="no compiled eq. 5 (no C compiler)")
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_compiled_obstacle_cost_equals_the_torch_path(dtype: torch.dtype):
    """Random rollouts around the obstacles (some steps of length 0, some points on obstacle
    points, where the distance is clamped), any thread count."""
    g = torch.Generator().manual_seed(0)
    traj = (torch.randn(40, 9, 5, 3, generator=g, dtype=torch.float64) * 0.1).to(dtype)
    traj[:, 3] = traj[:, 2]  # zero steps: no alignment
    o = (torch.randn(70, 3, generator=g, dtype=torch.float64) * 0.1).to(dtype)
    traj[0, 5, 1] = o[4]  # a rollout point on an obstacle point
    og = torch.randn(70, 3, generator=g, dtype=dtype)
    exact = obstacle_cost(traj.double(), o.double(), og.double())
    got = obstacle_cost(traj, o, og, compiled=True)
    assert got.dtype == dtype and got.shape == (40,)
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    torch.testing.assert_close(got.double(), exact, rtol=tol, atol=0)
    old = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        assert torch.equal(obstacle_cost(traj, o, og, compiled=True), got)
    finally:
        torch.set_num_threads(old)


def test_collision_cost_counts_steps_and_components():
    upper = torch.tensor([[[0.5, -0.1], [0.0, 0.3]], [[1.0, 1.0], [1.0, 1.0]]])  # (K=2, T=2, n=2)
    c = collision_cost(upper, 1000.0)
    assert c.tolist() == [2000.0, 0.0]


def test_exploration_cost():
    var = torch.tensor([[0.1, 0.2], [0.0, 0.0]])
    assert torch.allclose(exploration_cost(var), torch.tensor([-0.3, 0.0]))


def test_batched():
    gen = torch.Generator().manual_seed(0)
    traj = torch.randn(7, 5, 3, 3, generator=gen, dtype=torch.float64)
    o = torch.randn(4, 3, generator=gen, dtype=torch.float64)
    g = torch.randn(4, 3, generator=gen, dtype=torch.float64)
    goals = torch.randn(1, 3, generator=gen, dtype=torch.float64)
    idx = torch.tensor([1])
    jo = obstacle_cost(traj, o, g)
    jg = goal_cost(traj, goals, idx, 0.5, 1.0)
    for k in range(7):
        assert torch.isclose(jo[k], obstacle_cost(traj[k : k + 1], o, g)[0])
        assert torch.isclose(jg[k], goal_cost(traj[k : k + 1], goals, idx, 0.5, 1.0)[0])


def test_obstacle_cost_is_accurate_in_float32_in_a_large_scene():
    """The matmul-form distances keep float32 accuracy for pairs much closer than the scene size."""
    gen = torch.Generator().manual_seed(5)
    for scale in (0.3, 2.0, 20.0):
        o = 5.0 + torch.rand(40, 3, generator=gen, dtype=torch.float64) * scale
        traj = o.mean(0) + (torch.rand(64, 11, 2, 3, generator=gen, dtype=torch.float64) - 0.5) * scale
        traj[:8, 3, 0] = o[:8] + 2e-3 * scale  # some rollout points a few mm (scaled) from obstacles
        g = torch.randn(40, 3, generator=gen, dtype=torch.float64)
        traj, o, g = traj.float(), o.float(), g.float()  # the reference sees the same inputs
        ref = obstacle_cost(traj.double(), o.double(), g.double(), min_dist=1e-6)
        got = obstacle_cost(traj, o, g, min_dist=1e-6).double()
        torch.testing.assert_close(got, ref, rtol=2e-4, atol=0.0)


def test_obstacle_cost_chunks_are_bit_identical():
    """Chunking over samples bounds the memory at the rope's scale without changing a value."""
    gen = torch.Generator().manual_seed(2)
    for dtype, (k, t, n, m) in ((torch.float32, (60, 6, 5, 30)), (torch.float64, (41, 4, 3, 7))):
        traj = torch.rand(k, t + 1, n, 3, generator=gen, dtype=torch.float64).to(dtype)
        o = torch.rand(m, 3, generator=gen, dtype=torch.float64).to(dtype)
        g = torch.randn(m, 3, generator=gen, dtype=torch.float64).to(dtype)
        traj[:4, 2, 0] = o[:4] + 1e-5  # rows recomputed as |x - o|^2 in some chunks only
        whole = obstacle_cost(traj, o, g, chunk_pairs=1 << 30)
        for chunk in (1, t * n * m, 7 * t * n * m + 3):
            assert torch.equal(obstacle_cost(traj, o, g, chunk_pairs=chunk), whole)
