"""Odometry: one pipeline for every method (network and classic baselines), results folders, benchmark.

The names below load with their module when first used, so `selfvoxelo --help` and a bad option
answer before torch is imported.
"""

from __future__ import annotations

import importlib

_HOMES = {
    "MotionGuard": "guard",
    "MethodOptions": "method",
    "OdometryMethod": "method",
    "RegistrationFailed": "method",
    "Runtime": "method",
    "available_methods": "method",
    "make_method": "method",
    "OdometryPipeline": "pipeline",
    "OdometryResult": "pipeline",
    "parse_frames": "pipeline",
    "write_results": "results",
    "StageTimer": "timing",
}

__all__ = sorted(_HOMES)


def __getattr__(name: str):
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f".{_HOMES[name]}", __name__), name)
