"""KITTI camera-0 frame <-> LiDAR frame.

KITTI pose files give camera-0 poses; `Tr` (calib.txt) maps LiDAR points into camera 0. A LiDAR
pose is therefore T_lidar = Tr^-1 T_cam Tr, and writers apply the inverse so the official devkit
scores our files unchanged.
"""

from __future__ import annotations

import numpy as np

from .poses import inverse_pose


def camera_to_lidar(poses_cam: np.ndarray, Tr: np.ndarray) -> np.ndarray:
    return inverse_pose(Tr) @ np.asarray(poses_cam, dtype=np.float64) @ Tr


def lidar_to_camera(poses_lidar: np.ndarray, Tr: np.ndarray) -> np.ndarray:
    return Tr @ np.asarray(poses_lidar, dtype=np.float64) @ inverse_pose(Tr)
