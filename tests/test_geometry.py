import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from selfvoxelo import geometry as g
from selfvoxelo.geometry import torch_ops as tg


def random_rotations(rng, n):
    return Rotation.random(n, random_state=int(rng.integers(1 << 31)))


def test_quaternion_matrix_agree_with_scipy(rng):
    rot = random_rotations(rng, 200)
    q_xyzw = rot.as_quat()
    q_wxyz = q_xyzw[:, [3, 0, 1, 2]]
    assert np.allclose(g.quat_to_matrix(q_wxyz), rot.as_matrix(), atol=1e-12)
    q = g.matrix_to_quat(rot.as_matrix())
    assert np.all(q[:, 0] >= 0)
    expected = g.canonical_quaternion(q_wxyz)
    assert np.allclose(q, expected, atol=1e-12)


def test_matrix_to_quat_half_turns():
    # Rotations by pi about axes: the trace is -1 and naive formulas divide by zero.
    for axis in np.eye(3):
        R = Rotation.from_rotvec(np.pi * axis).as_matrix()
        assert np.allclose(g.quat_to_matrix(g.matrix_to_quat(R)), R, atol=1e-12)


def test_so3_exp_log_agree_with_scipy(rng):
    rot = random_rotations(rng, 200)
    rotvec = rot.as_rotvec()
    assert np.allclose(g.so3_exp(rotvec), rot.as_matrix(), atol=1e-12)
    assert np.allclose(g.so3_log(rot.as_matrix()), rotvec, atol=1e-9)
    tiny = rng.normal(size=(10, 3)) * 1e-10
    assert np.allclose(g.so3_log(g.so3_exp(tiny)), tiny, atol=1e-15)
    near_pi = np.array([[np.pi - 1e-7, 0, 0]])
    assert np.allclose(g.so3_log(g.so3_exp(near_pi)), near_pi, atol=1e-6)


def test_nearest_rotation_is_the_polar_factor(rng):
    # R (I + S) with S symmetric has polar decomposition R times a symmetric positive matrix,
    # so its nearest rotation is R itself.
    R = random_rotations(rng, 50).as_matrix()
    S = rng.normal(size=(50, 3, 3)) * 1e-3
    near = g.nearest_rotation(R @ (np.eye(3) + S + S.transpose(0, 2, 1)))
    assert np.allclose(near, R, atol=1e-12)
    # a float32 rotation comes back orthonormal to float64 precision
    single = g.nearest_rotation(R[0].astype(np.float32))
    assert single.dtype == np.float64 and np.allclose(single.T @ single, np.eye(3), atol=1e-14)
    # a reflection is never returned: the weakest axis flips
    assert np.linalg.det(g.nearest_rotation(np.diag([1.0, 1.0, -0.5]))) == pytest.approx(1.0)


def test_se3_exp_log_round_trip(rng):
    xi = np.concatenate([rng.normal(size=(100, 3)) * 5, random_rotations(rng, 100).as_rotvec() * 0.9], axis=1)
    T = g.se3_exp(xi)
    assert np.allclose(g.se3_log(T), xi, atol=1e-8)
    small = rng.normal(size=(10, 6)) * 1e-9
    assert np.allclose(g.se3_log(g.se3_exp(small)), small, atol=1e-15)
    # exp of a pure translation is that translation
    assert np.allclose(g.se3_exp(np.array([1.0, 2.0, 3.0, 0, 0, 0]))[:3, 3], [1, 2, 3])


def test_inverse_compose_relative_accumulate(rng):
    poses = g.make_pose(random_rotations(rng, 20).as_matrix(), rng.normal(size=(20, 3)))
    assert np.allclose(g.compose(poses[3], g.inverse_pose(poses[3])), np.eye(4), atol=1e-12)
    assert np.allclose(g.inverse_pose(poses), np.linalg.inv(poses), atol=1e-12)
    rel = g.relative_poses(poses)
    assert np.allclose(g.accumulate(rel, poses[0]), poses, atol=1e-10)


def test_camera_lidar_round_trip(rng):
    Tr = g.make_pose(random_rotations(rng, 1).as_matrix()[0], rng.normal(size=3))
    poses = g.make_pose(random_rotations(rng, 5).as_matrix(), rng.normal(size=(5, 3)))
    assert np.allclose(g.camera_to_lidar(g.lidar_to_camera(poses, Tr), Tr), poses, atol=1e-12)
    # A point seen in LiDAR frame i maps to the same world point through either chain.
    p = np.array([1.0, 2.0, 3.0, 1.0])
    cam = g.lidar_to_camera(poses, Tr)
    assert np.allclose(Tr @ poses[2] @ p, cam[2] @ Tr @ p)


def test_pose_files_round_trip(tmp_path, rng):
    poses = g.make_pose(random_rotations(rng, 7).as_matrix(), rng.normal(size=(7, 3)) * 100)
    g.write_kitti_poses(tmp_path / "a.txt", poses)
    assert np.allclose(g.read_kitti_poses(tmp_path / "a.txt"), poses, atol=1e-6)
    stamps = np.arange(7) * 0.1 + 1000.0
    g.write_tum_poses(tmp_path / "a.tum", poses, stamps)
    t2, p2 = g.read_tum_poses(tmp_path / "a.tum")
    assert np.allclose(t2, stamps) and np.allclose(p2, poses, atol=1e-6)
    # read_trajectory tells the two formats apart by their columns
    assert g.read_trajectory(tmp_path / "a.txt")[0] is None
    assert np.allclose(g.read_trajectory(tmp_path / "a.tum")[0], stamps)


def test_torch_ops_match_numpy(rng):
    rot = random_rotations(rng, 50)
    q = torch.tensor(rot.as_quat()[:, [3, 0, 1, 2]] * rng.choice([-1, 1], size=(50, 1)))
    R = tg.quat_to_matrix(q)
    assert torch.allclose(R, torch.tensor(rot.as_matrix()), atol=1e-12)
    assert torch.allclose(tg.matrix_to_quat(R), torch.tensor(g.matrix_to_quat(rot.as_matrix())), atol=1e-12)
    rotvec = torch.tensor(rot.as_rotvec())
    assert torch.allclose(tg.so3_exp(rotvec), R, atol=1e-12)
    assert torch.allclose(tg.so3_log(R), rotvec, atol=1e-9)
    pts = torch.randn(50, 10, 3, dtype=torch.float64)
    t = torch.randn(50, 3, dtype=torch.float64)
    out = tg.transform_points(R, t, pts)
    assert torch.allclose(out[0], pts[0] @ R[0].T + t[0])


def test_torch_quaternion_gradients_finite():
    q = torch.tensor([[0.9, 0.1, -0.2, 0.3]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: tg.quat_to_matrix(x), (q,))
    w = torch.zeros(1, 3, dtype=torch.float64, requires_grad=True)
    tg.so3_exp(w).sum().backward()
    assert torch.isfinite(w.grad).all()
