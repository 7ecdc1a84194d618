"""Absolute trajectory error (RMSE of positions, optional SE(3) Umeyama alignment) and per-frame
relative pose error (metres, degrees)."""

from __future__ import annotations

import numpy as np

from ..geometry import inverse_pose, relative_poses, rotation_angle


def umeyama_alignment(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Rigid 4x4 transform T minimising sum |T source_i - target_i|^2 (no scale), [N, 3] inputs."""
    mu_s, mu_t = source.mean(0), target.mean(0)
    cov = (target - mu_t).T @ (source - mu_s) / len(source)
    U, _, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = mu_t - R @ mu_s
    return T


def absolute_trajectory_error(gt: np.ndarray, est: np.ndarray, align: bool = True) -> float:
    """RMSE in metres of estimated positions against ground truth.

    With `align`, the estimate is first moved by the rigid transform that fits it best (Umeyama);
    without, both trajectories are compared as given (they share a first pose by construction).
    """
    p_gt, p_est = gt[:, :3, 3], est[:, :3, 3]
    if align:
        T = umeyama_alignment(p_est, p_gt)
        p_est = p_est @ T[:3, :3].T + T[:3, 3]
    return float(np.sqrt(np.mean(np.sum((p_est - p_gt) ** 2, axis=1))))


def relative_pose_errors(gt: np.ndarray, est: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame error of consecutive motions: (translation m [N-1], rotation deg [N-1])."""
    error = inverse_pose(relative_poses(est)) @ relative_poses(gt)
    return np.linalg.norm(error[:, :3, 3], axis=1), np.degrees(rotation_angle(error[:, :3, :3]))
