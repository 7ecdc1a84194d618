"""SE(3) in NumPy: 4x4 float64 homogeneous poses, exp/log, inverse, composition, relative motion.

Convention: a pose T maps points of its own frame into the world (x_world = R x + t); the relative
motion between frames i-1 and i is inv(T_{i-1}) T_i, which maps frame-i points into frame i-1.
"""

from __future__ import annotations

import numpy as np

from .rotations import nearest_rotation, skew, so3_exp, so3_log

_SMALL = 1e-8


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    R, t = np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def inverse_pose(T: np.ndarray) -> np.ndarray:
    """Closed-form inverse of rigid transforms (exact where np.linalg.inv is not)."""
    T = np.asarray(T, dtype=np.float64)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_pose(Rt, -(Rt @ T[..., :3, 3:4])[..., 0])


def compose(*poses: np.ndarray) -> np.ndarray:
    """Product T_1 T_2 ... T_n."""
    out = np.asarray(poses[0], dtype=np.float64)
    for T in poses[1:]:
        out = out @ np.asarray(T, dtype=np.float64)
    return out


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 pose to an [N, >=3] array; extra columns (reflectance) pass through."""
    points = np.asarray(points)
    out = points.copy()
    out[:, :3] = points[:, :3] @ T[:3, :3].T.astype(points.dtype) + T[:3, 3].astype(points.dtype)
    return out


def mirror_y(points: np.ndarray, plane_y: float = 0.0) -> np.ndarray:
    """An [N, 4] sweep mirrored about the plane y = `plane_y` (y -> 2 plane_y - y; at 0, the x-z
    plane): a drive on the other side of the road."""
    out = points * np.array([1, -1, 1, 1], dtype=points.dtype)
    if plane_y:
        out[:, 1] += 2 * plane_y
    return out


# The mirror y -> -y as a 4x4 matrix, its own inverse: a motion M of a pair is S M S for its mirror image.
MIRROR_Y = np.diag([1.0, -1.0, 1.0, 1.0])


def mean_motion(*motions: np.ndarray) -> np.ndarray:
    """The mean of 4x4 motions: translations averaged, the rotation nearest to the mean of theirs."""
    stacked = np.stack(motions)
    return make_pose(nearest_rotation(stacked[:, :3, :3].sum(0)), stacked[:, :3, 3].mean(0))


def relative_poses(poses: np.ndarray) -> np.ndarray:
    """[N, 4, 4] absolute poses -> [N-1, 4, 4] motions inv(T_{i-1}) T_i."""
    poses = np.asarray(poses, dtype=np.float64)
    return inverse_pose(poses[:-1]) @ poses[1:]


def accumulate(relatives: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """Inverse of `relative_poses`: [N-1] motions -> [N] absolute poses beginning at `start`."""
    relatives = np.asarray(relatives, dtype=np.float64)
    out = np.empty((len(relatives) + 1, 4, 4))
    out[0] = np.eye(4) if start is None else start
    for i, rel in enumerate(relatives):
        out[i + 1] = out[i] @ rel
    return out


def _left_jacobian_terms(theta: np.ndarray):
    small = theta < _SMALL
    safe = np.where(small, 1.0, theta)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    c = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (safe - np.sin(safe)) / safe**3)
    return b, c


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Pose of a twist xi = (rho, phi): translation part first, rotation vector second."""
    xi = np.asarray(xi, dtype=np.float64)
    rho, phi = xi[..., :3], xi[..., 3:]
    theta = np.linalg.norm(phi, axis=-1)[..., None, None]
    K = skew(phi)
    b, c = _left_jacobian_terms(theta)
    V = np.eye(3) + b * K + c * (K @ K)
    return make_pose(so3_exp(phi), (V @ rho[..., None])[..., 0])


def se3_log(T: np.ndarray) -> np.ndarray:
    """Twist (rho, phi) of a pose; inverse of `se3_exp` for rotation angles below pi."""
    T = np.asarray(T, dtype=np.float64)
    phi = so3_log(T[..., :3, :3])
    theta = np.linalg.norm(phi, axis=-1)[..., None, None]
    K = skew(phi)
    small = theta < 1e-5
    safe = np.where(small, 1.0, theta)
    # V^-1 = I - K/2 + d K^2 with d -> 1/12 as theta -> 0
    d = np.where(
        small, 1.0 / 12.0 + theta**2 / 720.0, (1.0 - safe * np.sin(safe) / (2.0 * (1.0 - np.cos(safe)))) / safe**2
    )
    V_inv = np.eye(3) - 0.5 * K + d * (K @ K)
    rho = (V_inv @ T[..., :3, 3:4])[..., 0]
    return np.concatenate([rho, phi], axis=-1)


def translation_norm(T: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.asarray(T)[..., :3, 3], axis=-1)


def apply_step(pose: np.ndarray, step: np.ndarray) -> np.ndarray:
    """`pose` moved on the left by `step` (translation, rotation vector): a point y it maps goes to
    R(w) y + t. The local parameterisation of the NDT and LOAM solvers: their Jacobians are [I, -[y]x]."""
    moved = np.eye(4)
    moved[:3, :3] = so3_exp(step[3:])
    moved[:3, 3] = step[:3]
    return moved @ pose
