"""KITTI odometry `calib.txt`: lines `NAME: 12 numbers` for P0-P3 and Tr (velodyne -> camera 0)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import atomic
from ..errors import DataError


def read_calib(path: str | Path) -> dict[str, np.ndarray]:
    """Every entry as a 3x4 float64 matrix."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "calib.txt not found (KITTI needs Tr, velodyne -> camera 0, to read poses)")
    entries = {}
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        name, sep, values = line.partition(":")
        if not sep:
            raise DataError(path, f"line {number} is not 'NAME: numbers'")
        try:
            numbers = np.array([float(v) for v in values.split()], dtype=np.float64)
        except ValueError:
            raise DataError(path, f"line {number} ({name.strip()}) is not numeric") from None
        if numbers.size != 12 or not np.all(np.isfinite(numbers)):
            raise DataError(path, f"{name.strip()} has {numbers.size} numbers, expected 12 finite ones")
        entries[name.strip()] = numbers.reshape(3, 4)
    return entries


def read_velo_to_cam(path: str | Path) -> np.ndarray:
    """`Tr` as a 4x4 rigid transform, checked to be a rotation."""
    calib = read_calib(path)
    if "Tr" not in calib:
        raise DataError(path, f"no Tr entry (velodyne -> camera 0); found {', '.join(calib) or 'nothing'}")
    Tr = np.eye(4)
    Tr[:3, :] = calib["Tr"]
    R = Tr[:3, :3]
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-3 or np.linalg.det(R) < 0:
        raise DataError(path, "Tr is not a rigid transform")
    return Tr


def write_calib(path: str | Path, Tr: np.ndarray, projections: dict[str, np.ndarray]) -> None:
    """Write P0..P3 (3x4) and Tr in KITTI's format."""
    lines = [f"{name}: " + " ".join(f"{v:.12e}" for v in np.asarray(P).reshape(-1)) for name, P in projections.items()]
    lines.append("Tr: " + " ".join(f"{v:.12e}" for v in np.asarray(Tr)[:3, :].reshape(-1)))
    atomic.write_text(path, "\n".join(lines) + "\n")
