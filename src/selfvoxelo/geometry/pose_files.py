"""Pose text files: KITTI (12 numbers a line, the top 3x4 of each pose) and TUM
(`timestamp tx ty tz qx qy qz qw`). Readers give clear one-line errors; writers are atomic."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import atomic
from ..errors import DataError
from .poses import make_pose
from .rotations import matrix_to_quat, quat_to_matrix


def _read_table(path: Path, columns: tuple[int, ...], what: str) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise DataError(path, f"{what} file not found")
    rows = []
    with open(path) as f:
        for number, line in enumerate(f, start=1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            fields = text.replace(",", " ").split()
            if len(fields) not in columns:
                want = " or ".join(str(c) for c in columns)
                raise DataError(path, f"line {number} has {len(fields)} numbers, expected {want} ({what})")
            try:
                values = [float(x) for x in fields]
            except ValueError:
                raise DataError(path, f"line {number} is not numeric: {text[:60]!r}") from None
            if not np.all(np.isfinite(values)):
                raise DataError(path, f"line {number} holds NaN or inf")
            rows.append(values)
    if not rows:
        raise DataError(path, f"{what} file holds no poses")
    widths = {len(r) for r in rows}
    if len(widths) > 1:
        raise DataError(path, f"lines mix {sorted(widths)} numbers")
    return np.asarray(rows, dtype=np.float64)


def read_kitti_poses(path: str | Path) -> np.ndarray:
    """[N, 4, 4] poses from a KITTI pose file."""
    table = _read_table(Path(path), (12,), "KITTI poses")
    poses = np.tile(np.eye(4), (len(table), 1, 1))
    poses[:, :3, :] = table.reshape(-1, 3, 4)
    return poses


def read_tum_poses(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(timestamps [N], poses [N, 4, 4]) from a TUM trajectory file."""
    table = _read_table(Path(path), (8,), "TUM poses")
    q_wxyz = table[:, [7, 4, 5, 6]]
    if np.any(np.abs(np.linalg.norm(q_wxyz, axis=1) - 1.0) > 1e-3):
        raise DataError(path, "a quaternion is not of unit length")
    return table[:, 0], make_pose(quat_to_matrix(q_wxyz), table[:, 1:4])


def read_trajectory(path: str | Path) -> tuple[np.ndarray | None, np.ndarray]:
    """(timestamps or None, poses) from a KITTI or TUM file, told apart by the number of columns."""
    table = _read_table(Path(path), (12, 8), "KITTI or TUM poses")
    if table.shape[1] == 12:
        return None, read_kitti_poses(path)
    return read_tum_poses(path)


def format_kitti_poses(poses: np.ndarray) -> str:
    poses = np.asarray(poses, dtype=np.float64)
    return "".join(" ".join(f"{v:.9e}" for v in T[:3, :].reshape(-1)) + "\n" for T in poses)


def write_kitti_poses(path: str | Path, poses: np.ndarray) -> None:
    atomic.write_text(path, format_kitti_poses(poses))


def write_tum_poses(path: str | Path, poses: np.ndarray, timestamps: np.ndarray | None = None) -> None:
    poses = np.asarray(poses, dtype=np.float64)
    if timestamps is None:
        timestamps = np.arange(len(poses), dtype=np.float64) * 0.1
    q = matrix_to_quat(poses[:, :3, :3])
    lines = []
    for stamp, T, (w, x, y, z) in zip(timestamps, poses, q):
        tx, ty, tz = T[:3, 3]
        lines.append(f"{stamp:.6f} {tx:.9f} {ty:.9f} {tz:.9f} {x:.9f} {y:.9f} {z:.9f} {w:.9f}\n")
    atomic.write_text(path, "".join(lines))
