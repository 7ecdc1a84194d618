"""Evaluation: the KITTI odometry metric (as the devkit), ATE/RPE, tables and plots."""

from .kitti_metric import SEGMENT_LENGTHS, SegmentErrors, segment_errors
from .report import SequenceScore, format_table, metrics_json, score_directories, score_sequence
from .trajectory_errors import absolute_trajectory_error, relative_pose_errors, umeyama_alignment

__all__ = [
    "SEGMENT_LENGTHS",
    "SegmentErrors",
    "SequenceScore",
    "absolute_trajectory_error",
    "format_table",
    "metrics_json",
    "relative_pose_errors",
    "score_directories",
    "score_sequence",
    "segment_errors",
    "umeyama_alignment",
]
