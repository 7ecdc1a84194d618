"""Apollo-SouthBay: `ROOT/{TrainData,TestData,MapData}/<route>/<date>/pcds/N.pcd` (N from 1) and
`.../<date>/poses/gt_poses.txt`, one line per sweep: `index timestamp x y z qx qy qz qw`, the
LiDAR pose in the world. A sequence is named by its path below ROOT, e.g.
`TestData/BaylandsToSeafood/2018-10-05-11-12-12`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DataError
from ..geometry import make_pose, quat_to_matrix
from .point_files import read_pcd
from .sequence import LidarSequence, default_timestamps, natural_key

SPLITS = ("TrainData", "TestData", "MapData")


def is_apollo_root(path: Path) -> bool:
    return any((path / split).is_dir() for split in SPLITS)


def apollo_sequences(root: str | Path) -> list[str]:
    """Every `<split>/<route>/<date>` below ROOT that holds a pcds folder."""
    root = Path(root)
    return sorted(
        str(p.parent.relative_to(root)) for split in SPLITS for p in (root / split).glob("*/*/pcds") if p.is_dir()
    )


def read_apollo_poses(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(1-based indices, timestamps, [N, 4, 4] poses) from gt_poses.txt."""
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 9:
            raise DataError(
                path, f"line {number} has {len(fields)} numbers, expected 9 (index timestamp x y z qx qy qz qw)"
            )
        try:
            rows.append([float(v) for v in fields])
        except ValueError:
            raise DataError(path, f"line {number} is not numeric") from None
    table = np.asarray(rows, dtype=np.float64)
    if not len(table) or not np.all(np.isfinite(table)):
        raise DataError(path, "holds no poses or holds NaN/inf")
    q_wxyz = table[:, [8, 5, 6, 7]]
    return table[:, 0].astype(int), table[:, 1], make_pose(quat_to_matrix(q_wxyz), table[:, 2:5])


class ApolloSouthBay(LidarSequence):
    def __init__(self, root: str | Path, sequence: str | None = None, ground_truth: bool = True):
        root = Path(root)
        self.folder = root / sequence if sequence else root
        pcds = self.folder / "pcds"
        if not pcds.is_dir():
            available = ", ".join(apollo_sequences(root)) or "none"
            raise DataError(pcds, f"no such Apollo-SouthBay sequence (sequences here: {available})")
        self.name = sequence or self.folder.name
        self.files = sorted(pcds.glob("*.pcd"), key=natural_key)
        if not self.files:
            raise DataError(pcds, "holds no .pcd sweeps")
        self.timestamps = default_timestamps(len(self.files))
        self.poses_path = self.folder / "poses" / "gt_poses.txt"
        self.poses = None
        if ground_truth and self.poses_path.is_file():
            indices, stamps, poses = read_apollo_poses(self.poses_path)
            self.poses = self._check_poses(poses, self.poses_path)
            numbers = np.array([int(p.stem) for p in self.files if p.stem.isdigit()])
            if len(numbers) == len(indices) and not np.array_equal(numbers, indices):
                raise DataError(self.poses_path, "pose indices do not match the pcd file numbers")
            self.timestamps = stamps

    def __len__(self) -> int:
        return len(self.files)

    def _read(self, index: int) -> np.ndarray:
        return read_pcd(self.files[index])

    def _source(self, index: int) -> str:
        return str(self.files[index])
