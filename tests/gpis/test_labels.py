"""Dynamics labels (eqs. 2-3), visual labels and label cleaning: hand-computed expectations."""

import numpy as np
import pytest
import torch

from online_gpis.gpis.labels import (
    VisualLabeller,
    VisualLabels,
    clean_labels,
    dynamics_labels,
)
from online_gpis.perception import Camera, Frame


def test_dynamics_labels_eq2_eq3():
    x_t = torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    x_pred = torch.tensor([[0.03, 0.0, 0.0], [1.0, 1.04, 1.0], [0.0, 0.0, 0.02]])
    x_next = torch.tensor([[0.03, 0.0, 0.0], [1.0, 1.01, 1.0], [0.0, 0.0, 0.0]])
    lab = dynamics_labels(x_t, x_next, x_pred, gamma=1.0, delta=0.25)
    # free motion -> 1; a quarter of the predicted motion -> 0.25; stopped -> 0
    torch.testing.assert_close(lab.visited_labels, torch.tensor([1.0, 0.25, 0.0], dtype=torch.float64))
    torch.testing.assert_close(lab.pred_labels, torch.tensor([1.0, -0.5, -1.0], dtype=torch.float64))
    # predicted point interpolated by delta between X_t and X^_t+1
    torch.testing.assert_close(lab.pred[1], torch.tensor([1.0, 1.01, 1.0], dtype=torch.float64))
    torch.testing.assert_close(lab.visited, x_next.double())
    assert lab.keep_pred.all()


def test_gamma_tolerates_freespace_error_and_clips_at_one():
    x_t = torch.zeros(2, 3)
    x_pred = torch.tensor([[0.04, 0.0, 0.0], [0.04, 0.0, 0.0]])
    x_next = torch.tensor([[0.03, 0.0, 0.0], [0.06, 0.0, 0.0]])
    lab = dynamics_labels(x_t, x_next, x_pred, gamma=1.5)
    # 1.5 * 0.75 = 1.125 -> 1; 1.5 * 1.5 -> 1
    torch.testing.assert_close(lab.visited_labels, torch.ones(2, dtype=torch.float64))


def test_projection_ratio_reads_sliding_as_obstructed():
    x_t = torch.zeros(3, 3)
    x_pred = torch.tensor([[0.03, 0.03, 0.0], [0.03, 0.0, 0.0], [0.03, 0.0, 0.0]])  # diagonal, +x, +x
    x_next = torch.tensor([[0.03, 0.0, 0.0], [0.0, 0.03, 0.0], [-0.03, 0.0, 0.0]])  # slide, sideways, back
    dist = dynamics_labels(x_t, x_next, x_pred)
    proj = dynamics_labels(x_t, x_next, x_pred, ratio="projection")
    # eq. 2 (distance): 0.03 / 0.0424 = 0.707, sideways and backwards at full speed read as free
    torch.testing.assert_close(dist.visited_labels, torch.tensor([2**-0.5, 1.0, 1.0], dtype=torch.float64))
    # projection: (0.03 * 0.03) / (2 * 0.03^2) = 0.5; no progress -> 0; backwards floored at 0
    torch.testing.assert_close(proj.visited_labels, torch.tensor([0.5, 0.0, 0.0], dtype=torch.float64))
    torch.testing.assert_close(proj.pred_labels, torch.tensor([0.0, -1.0, -1.0], dtype=torch.float64))
    with pytest.raises(ValueError, match="ratio"):
        dynamics_labels(x_t, x_next, x_pred, ratio="angle")


def test_split_ratio_keeps_visited_free_and_puts_the_predicted_point_inside():
    x_t = torch.zeros(4, 3)
    # a 45-degree slide along a wall, free motion, a dead stop, a shallow 11-degree slide
    x_pred = torch.tensor([[0.03, 0.03, 0.0], [0.03, 0.0, 0.0], [0.03, 0.0, 0.0], [0.006, 0.03, 0.0]])
    x_next = torch.tensor([[0.0, 0.03, 0.0], [0.03, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.03, 0.0]])
    split = dynamics_labels(x_t, x_next, x_pred, ratio="split")
    dist = dynamics_labels(x_t, x_next, x_pred)
    torch.testing.assert_close(split.visited_labels, dist.visited_labels)  # eq. 2 for the visited point
    p = (x_pred.double() - x_t.double()).norm(dim=-1)
    kept = 1 - (x_next.double() - x_pred.double()).norm(dim=-1) / p  # 0.293, 1, 0, 0.804
    torch.testing.assert_close(split.pred_labels, 2 * kept - 1)
    assert split.pred_labels[0] < -0.4 < 0.41 < dist.pred_labels[0]  # the slide: interior, not free
    assert split.pred_labels[1] == 1.0 and split.pred_labels[2] == -1.0  # the extremes agree with eq. 2
    # an error larger than the predicted motion (pushed back) floors at 0: label -1
    back = dynamics_labels(x_t[:1], torch.tensor([[-0.03, 0.0, 0.0]]), x_pred[1:2], ratio="split")
    assert back.pred_labels.tolist() == [-1.0]
    # delta < 1: the interpolated point's Y moves from eq. 2's toward the kept share by delta
    quarter = dynamics_labels(x_t, x_next, x_pred, delta=0.25, ratio="split")
    y = dist.visited_labels
    torch.testing.assert_close(quarter.pred_labels, 2 * (y + 0.25 * (kept - y)) - 1)


def test_zero_predicted_displacement():
    x_t = torch.zeros(2, 3)
    x_pred = torch.tensor([[0.0, 0.0, 0.0], [1e-9, 0.0, 0.0]])
    x_next = torch.tensor([[0.01, 0.0, 0.0], [0.0, 0.0, 0.0]])
    lab = dynamics_labels(x_t, x_next, x_pred, min_pred_disp=1e-6)
    assert lab.visited_labels.tolist() == [1.0, 1.0]  # reached, nothing to infer
    assert not lab.keep_pred.any()  # no predicted point added
    pts, y = lab.points_and_labels()
    assert pts.shape == (2, 3) and y.tolist() == [1.0, 1.0]
    assert torch.isfinite(lab.pred_labels).all()


def test_dynamics_label_errors():
    z = torch.zeros(2, 3)
    with pytest.raises(ValueError, match="NaN"):
        dynamics_labels(z, torch.full((2, 3), float("nan")), z)
    with pytest.raises(ValueError, match="shapes differ"):
        dynamics_labels(z, torch.zeros(3, 3), z)
    with pytest.raises(ValueError, match="gamma"):
        dynamics_labels(z, z, z, gamma=0.9)
    with pytest.raises(ValueError, match="delta"):
        dynamics_labels(z, z, z, delta=0.0)


def test_visibility_and_contact(down_camera):
    cam = down_camera
    depth = np.full((80, 100), 2.0)  # the floor z = 0 everywhere
    depth[:, :50] = 1.5  # a 0.5 m tall block on the left half of the image (world x < 0)
    cloud = np.array([[0.5, 0.0, 0.0], [-0.5, 0.0, 0.5]])
    vl = VisualLabeller(cam, depth, cloud, r_c=0.01)
    pts = np.array(
        [
            [0.3, 0.0, 1.0],  # above the floor, right half: visible
            [-0.5, 0.0, 0.2],  # below the block top (depth 1.8 > 1.5): occluded
            [0.5, 0.0, 0.005],  # on the floor near a cloud point: contact
            [5.0, 0.0, 1.0],  # outside the image: not visible
            [0.0, 0.0, 3.0],  # behind the camera
        ]
    )
    lab = vl(pts)
    assert lab.visible.tolist() == [True, False, True, False, False]
    assert lab.contact.tolist() == [False, False, True, False, False]


def test_clean_labels():
    x_t = torch.zeros(3, 3)
    x_pred = torch.tensor([[0.03, 0.0, 0.0]] * 3)
    x_next = torch.tensor([[0.0, 0.0, 0.0]] * 3)  # all stuck -> Y = 0, pred -1
    lab = dynamics_labels(x_t, x_next, x_pred)
    vis = VisualLabels(visible=np.array([True, False, True]), contact=np.array([False, False, True]))
    out = clean_labels(lab, vis)
    # 0: visible free space -> 1, prediction dropped; 1: untouched; 2: contact wins -> 0, kept
    assert out.visited_labels.tolist() == [1.0, 0.0, 0.0]
    assert out.keep_pred.tolist() == [False, True, True]
    pts, y = out.points_and_labels()
    assert pts.shape == (5, 3) and y.tolist() == [1.0, 0.0, 0.0, -1.0, -1.0]


def test_labeller_validation():
    k = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    e = np.eye(4)
    cam = Camera(k, e, 100, 80)
    with pytest.raises(ValueError, match="depth image shape"):
        VisualLabeller(cam, np.ones((10, 10)), np.zeros((1, 3)), 0.01)
    with pytest.raises(ValueError, match="empty"):
        VisualLabeller(cam, np.ones((80, 100)), np.zeros((0, 3)), 0.01)
    with pytest.raises(ValueError, match="r_c"):
        VisualLabeller(cam, np.ones((80, 100)), np.zeros((1, 3)), 0.0)


def test_visibility_is_the_papers_scene_test_and_frame_is_an_option(down_camera):
    cam = down_camera
    depth = np.full((80, 100), 2.0)  # D: the floor
    pts = np.array([[0.2, 0.1, 1.0], [-0.2, -0.1, 1.0]])  # both in front of D
    now = depth.copy()
    u, v, _ = cam.project(pts[:1])
    now[int(v[0]) - 2 : int(v[0]) + 3, int(u[0]) - 2 : int(u[0]) + 3] = 0.5  # an arm in front of point 0
    frame = Frame(now, np.zeros_like(now, dtype=bool), cam)
    # the paper's rule: z < D, D captured without robot and object; the current frame is ignored
    paper = VisualLabeller(cam, depth, np.array([[5.0, 5.0, 5.0]]), r_c=0.01)
    assert paper(pts).visible.tolist() == [True, True]
    assert paper(pts, frame).visible.tolist() == [True, True]
    # the option: also nothing nearer in the current frame
    lab = VisualLabeller(cam, depth, np.array([[5.0, 5.0, 5.0]]), r_c=0.01, visibility="frame")
    assert lab(pts).visible.tolist() == [True, True]
    assert lab(pts, frame).visible.tolist() == [False, True]
    with pytest.raises(ValueError, match="visibility must be"):
        VisualLabeller(cam, depth, np.array([[5.0, 5.0, 5.0]]), r_c=0.01, visibility="now")
    with pytest.raises(ValueError, match="must match the camera"):
        Frame(np.zeros((3, 3)), np.zeros((3, 3), bool), cam)
    # the object's pixels back-project onto the object
    mask = np.zeros((80, 100), bool)
    mask[30, 70] = True
    pts_obj = Frame(np.full((80, 100), 1.0), mask, cam).object_points()
    np.testing.assert_allclose(pts_obj, [[0.205, 0.095, 1.0]], atol=1e-9)


def test_contact_from_the_surface_subtracts_the_component_radius(down_camera):
    cam = down_camera
    depth = np.full((80, 100), 2.0)
    cloud = np.array([[0.0, 0.0, 1.0]])
    pts = np.array([[0.0, 0.0, 1.015], [0.0, 0.0, 1.025]])  # 1.5 and 2.5 cm from P
    centre = VisualLabeller(cam, depth, cloud, r_c=0.01)
    assert centre(pts).contact.tolist() == [False, False]  # a link centre never comes within r_c
    surface = VisualLabeller(cam, depth, cloud, r_c=0.01, contact_offset=0.01)
    assert surface(pts).contact.tolist() == [True, False]
    with pytest.raises(ValueError, match="contact_offset"):
        VisualLabeller(cam, depth, cloud, r_c=0.01, contact_offset=-1.0)
