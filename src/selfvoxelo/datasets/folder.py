"""A folder of sweep files (`.bin`, `.pcd`, `.ply` or `.npy`) in natural name order.

Ground truth, when present, is a KITTI or TUM poses file given explicitly, or found as
`poses.txt` / `poses.tum` in the folder or its parent; it is taken to be in the LiDAR frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DataError
from ..geometry import read_trajectory
from .point_files import POINT_SUFFIXES, read_point_file
from .sequence import LidarSequence, default_timestamps, natural_key

POSES_FILE_NAMES = ("poses.txt", "poses.tum")


def sweep_files(folder: Path) -> list[Path]:
    """The sweep files of a folder, all of one type, in natural order (empty if none)."""
    by_type: dict[str, list[Path]] = {}
    for p in folder.iterdir():
        if p.is_file() and p.suffix.lower() in POINT_SUFFIXES:
            by_type.setdefault(p.suffix.lower(), []).append(p)
    if len(by_type) > 1:
        raise DataError(folder, f"mixes sweep types {', '.join(sorted(by_type))}; keep one type a folder")
    files = next(iter(by_type.values()), [])
    return sorted(files, key=natural_key)


class PointCloudFolder(LidarSequence):
    def __init__(self, folder: str | Path, poses_file: str | Path | None = None, ground_truth: bool = True):
        self.folder = Path(folder)
        self.name = self.folder.name
        self.files = sweep_files(self.folder)
        if not self.files:
            raise DataError(self.folder, f"holds no sweep files ({', '.join(POINT_SUFFIXES)})")
        self.timestamps = default_timestamps(len(self.files))
        self.poses_path = (Path(poses_file) if poses_file else self._find_poses()) if ground_truth else None
        self.poses = None
        if self.poses_path is not None:
            stamps, poses = read_trajectory(self.poses_path)
            self.poses = self._check_poses(poses, self.poses_path)
            if stamps is not None:
                self.timestamps = np.asarray(stamps, dtype=np.float64)

    def _find_poses(self) -> Path | None:
        for folder in (self.folder, self.folder.parent):
            for name in POSES_FILE_NAMES:
                if (folder / name).is_file():
                    return folder / name
        return None

    def __len__(self) -> int:
        return len(self.files)

    def _read(self, index: int) -> np.ndarray:
        return read_point_file(self.files[index])

    def _source(self, index: int) -> str:
        return str(self.files[index])
