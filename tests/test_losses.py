"""Each loss is lower at the true relative motion than at perturbed ones; the ICP residual recovers
the truth; gradients are finite. Real KITTI 07 pairs here (simulated pairs in test_training.py)."""

import numpy as np
import pytest
import small_gicp
import torch

from selfvoxelo import geometry as g
from selfvoxelo.datasets import open_dataset
from selfvoxelo.geometry import torch_ops as tg
from selfvoxelo.losses import (
    LossConfig,
    PairInputs,
    SelfSupervisedLoss,
    UncertaintyWeight,
    deep_flow_supervision_loss,
    ego_motion_flow,
    euclidean_loss,
    icp_residual,
    nearest_neighbors,
    range_alignment_loss,
    rectified_motion,
    spherical_reprojection_loss,
    transformation_residual_loss,
)


def downsampled_with_normals(points, voxel=0.15):
    """Independent of selfvoxelo's preprocessing: small_gicp voxel grid + PCA normals toward the sensor."""
    cloud = small_gicp.voxelgrid_sampling(points[:, :3].astype(np.float64), voxel, 2)
    small_gicp.estimate_normals(cloud, small_gicp.KdTree(cloud, 2), 20, 2)
    p, n = cloud.points()[:, :3], cloud.normals()[:, :3]
    n = np.where(((n * p).sum(1) > 0)[:, None], -n, n)
    return torch.tensor(p, dtype=torch.float32), torch.tensor(n, dtype=torch.float32)


@pytest.fixture(scope="module")
def kitti_pair():
    from conftest import shared_path

    seq = open_dataset(shared_path("kitti_sweeps"), "07")
    p0, _ = downsampled_with_normals(seq[0])
    p1, n1 = downsampled_with_normals(seq[1])
    # Paper Eq. 1: x_t = R x_{t-1} + t, i.e. the inverse of the pose motion inv(T_{t-1}) T_t.
    motion = g.inverse_pose(g.inverse_pose(seq.poses[0]) @ seq.poses[1])
    R = torch.tensor(motion[:3, :3], dtype=torch.float32)
    t = torch.tensor(motion[:3, 3], dtype=torch.float32)
    return p0, p1, n1, R, t


def perturbations(R, t):
    yield "truth", R, t
    for axis in range(3):
        d = torch.zeros(3)
        d[axis] = 0.3
        yield f"0.3 m along {'xyz'[axis]}", R, t + d
    for axis in range(3):
        w = np.zeros(3)
        w[axis] = np.radians(1.0)
        yield f"1 deg about {'xyz'[axis]}", torch.tensor(g.so3_exp(w), dtype=torch.float32) @ R, t


def loss_values(p0, p1, n1, R, t):
    ones0, ones1 = torch.ones(len(p0)), torch.ones(len(p1))
    out = {}
    for label, Rc, tc in perturbations(R, t):
        moved = tg.transform_points(Rc, tc, p0)
        match = nearest_neighbors(p1, moved)
        R_star, t_star = rectified_motion(Rc, tc, icp_residual(moved, p1, n1, ones0, ones1))
        flow_pred = [(p1, torch.zeros(len(p1), dtype=torch.long), ego_motion_flow(p1, Rc, tc))]
        out[label] = {
            "sr": spherical_reprojection_loss(p1, moved, match).item(),
            "eu": euclidean_loss(p1, moved, match).item(),
            "ra": range_alignment_loss(p1, moved, match, ones1, gamma=0.05).item(),
            "tr": transformation_residual_loss(Rc, tc, R_star, t_star, UncertaintyWeight(), UncertaintyWeight()).item(),
            "fs": deep_flow_supervision_loss(flow_pred, R_star[None], t_star[None], [1.0], UncertaintyWeight()).item(),
        }
    return out


def test_every_loss_is_lowest_at_the_true_motion_on_real_kitti(kitti_pair):
    values = loss_values(*kitti_pair)
    truth = values.pop("truth")
    for label, perturbed in values.items():
        for term in truth:
            assert truth[term] < perturbed[term], f"{term} at truth {truth[term]:.6g} >= at {label} {perturbed[term]:.6g}"


def test_icp_residual_recovers_a_large_perturbation_on_real_kitti(kitti_pair):
    p0, p1, n1, R, t = kitti_pair
    Rc = torch.tensor(g.so3_exp(np.array([0, 0, np.radians(2.0)])), dtype=torch.float32) @ R
    tc = t + torch.tensor([0.4, 0.3, 0.0])  # 0.5 m and 2 deg off
    moved = tg.transform_points(Rc, tc, p0)
    residual = icp_residual(moved, p1, n1, iterations=10, max_distance=1.0)
    R_star, t_star = rectified_motion(Rc, tc, residual)
    assert (t_star - t).norm() < 0.02
    assert np.degrees(g.rotation_angle((R_star @ R.T).double().numpy())) < 0.1


def test_confidence_weights_in_icp_ignore_a_moving_cluster():
    # A static box room plus a cluster that moves 1 m between sweeps: with its confidences near
    # zero the residual follows the room; epsilon keeps a floor, so it must stay small.
    rng = np.random.default_rng(0)
    faces = []
    for axis in range(3):
        for side in (-5.0, 5.0):
            f = rng.uniform(-5, 5, size=(1500, 3))
            f[:, axis] = side
            faces.append(f)
    room = np.concatenate(faces)
    cluster = rng.normal(scale=0.4, size=(3000, 3)) + [2.0, 1.0, 0.0]
    prev = np.concatenate([room, cluster])
    curr = np.concatenate([room, cluster + [1.0, 0.0, 0.0]])
    normals = np.zeros_like(curr)
    for k, (axis, side) in enumerate([(a, s) for a in range(3) for s in (-5.0, 5.0)]):
        normals[k * 1500:(k + 1) * 1500, axis] = -np.sign(side)
    normals[len(room):] = rng.normal(size=(3000, 3))
    normals[len(room):] /= np.linalg.norm(normals[len(room):], axis=1, keepdims=True)
    prev_t, curr_t, n_t = (torch.tensor(a, dtype=torch.float32) for a in (prev, curr, normals))
    conf = torch.ones(len(curr))
    conf[len(room):] = 1e-3
    weighted = icp_residual(prev_t, curr_t, n_t, conf, conf, max_distance=2.0, epsilon=0.0)
    plain = icp_residual(prev_t, curr_t, n_t, max_distance=2.0)
    assert weighted.translation.norm() < 0.01
    assert plain.translation.norm() > 3 * weighted.translation.norm()


def test_gradients_are_finite_and_reach_the_motion(kitti_pair):
    p0, p1, n1, R, t = kitti_pair
    q = torch.tensor(g.matrix_to_quat(R.double().numpy()), dtype=torch.float32).requires_grad_(True)
    t_param = (t + 0.1).clone().requires_grad_(True)
    logit0 = torch.zeros(len(p0), requires_grad=True)
    logit1 = torch.zeros(len(p1), requires_grad=True)
    loss = SelfSupervisedLoss(LossConfig())
    pair = PairInputs(p0, p1, n1, torch.sigmoid(logit0), torch.sigmoid(logit1), tg.quat_to_matrix(q), t_param)
    flows = [(p1[:500], torch.zeros(500, dtype=torch.long), torch.zeros(500, 3, requires_grad=True))]
    out = loss([pair], flows)
    assert set(out) >= {"sr", "ra", "tr", "fs", "total"}
    out["total"].backward()
    for tensor in (q, t_param, logit0, logit1, loss.u_alpha.s, loss.u_beta.s, flows[0][2]):
        assert tensor.grad is not None and torch.isfinite(tensor.grad).all()
    assert t_param.grad.norm() > 0 and q.grad.norm() > 0


def test_ablation_switches_choose_the_terms(kitti_pair):
    p0, p1, n1, R, t = kitti_pair
    pair = PairInputs(p0, p1, n1, torch.full((len(p0),), 0.5), torch.full((len(p1),), 0.5), R, t)
    eu_only = SelfSupervisedLoss(LossConfig(euclidean=True, range_alignment=False, transformation_residual=False,
                                            flow_supervision=False))([pair])
    assert "eu" in eu_only and "sr" not in eu_only and "tr" not in eu_only
    assert eu_only["total"].item() == pytest.approx(eu_only["eu"].item())
    no_conf = SelfSupervisedLoss(LossConfig(confidence=False, transformation_residual=False, flow_supervision=False))([pair])
    conf = SelfSupervisedLoss(LossConfig(transformation_residual=False, flow_supervision=False))([pair])
    # With confidence 0.5 everywhere, L_sr is scaled by 0.25 against the unweighted one.
    assert conf["sr"].item() == pytest.approx(0.25 * no_conf["sr"].item(), rel=1e-5)
