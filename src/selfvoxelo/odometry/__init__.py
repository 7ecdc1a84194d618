"""Odometry: one pipeline for every method (network and classic baselines), results folders, benchmark."""

from .guard import MotionGuard
from .method import MethodOptions, OdometryMethod, RegistrationFailed, Runtime, available_methods, make_method
from .pipeline import OdometryPipeline, OdometryResult, parse_frames
from .results import write_results
from .timing import StageTimer

__all__ = [
    "MethodOptions",
    "MotionGuard",
    "OdometryMethod",
    "OdometryPipeline",
    "OdometryResult",
    "RegistrationFailed",
    "Runtime",
    "StageTimer",
    "available_methods",
    "make_method",
    "parse_frames",
    "write_results",
]
