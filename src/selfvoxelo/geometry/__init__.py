"""Geometry: SO(3)/SE(3) in NumPy (`rotations`, `poses`) and torch (`torch_ops`), pose files, KITTI frames."""

from .frames import camera_to_lidar, lidar_to_camera
from .pose_files import read_kitti_poses, read_trajectory, read_tum_poses, write_kitti_poses, write_tum_poses
from .poses import (
    MIRROR_Y,
    accumulate,
    compose,
    inverse_pose,
    make_pose,
    mean_motion,
    mirror_y,
    relative_poses,
    se3_exp,
    se3_log,
    transform_points,
    translation_norm,
)
from .rotations import (
    canonical_quaternion,
    matrix_to_quat,
    nearest_rotation,
    quat_multiply,
    quat_to_matrix,
    rotation_angle,
    skew,
    so3_exp,
    so3_log,
    yaw_deg,
)

__all__ = [
    "accumulate",
    "camera_to_lidar",
    "canonical_quaternion",
    "compose",
    "inverse_pose",
    "lidar_to_camera",
    "make_pose",
    "matrix_to_quat",
    "nearest_rotation",
    "quat_multiply",
    "quat_to_matrix",
    "read_kitti_poses",
    "read_trajectory",
    "read_tum_poses",
    "relative_poses",
    "rotation_angle",
    "se3_exp",
    "se3_log",
    "skew",
    "so3_exp",
    "so3_log",
    "transform_points",
    "translation_norm",
    "write_kitti_poses",
    "write_tum_poses",
    "yaw_deg",
]
