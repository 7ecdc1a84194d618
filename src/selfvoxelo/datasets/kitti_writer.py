"""Write a sequence in the KITTI odometry layout, sweep by sweep (memory stays flat):
`ROOT/sequences/NN/{velodyne/NNNNNN.bin, calib.txt, times.txt}` and `ROOT/poses/NN.txt`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import atomic
from ..errors import DataError
from ..geometry import lidar_to_camera, write_kitti_poses
from .kitti_calib import write_calib


class KittiWriter:
    def __init__(
        self,
        root: str | Path,
        sequence: str,
        Tr: np.ndarray,
        projections: dict[str, np.ndarray],
        overwrite: bool = False,
    ):
        self.root = Path(root)
        self.sequence = sequence
        self.folder = self.root / "sequences" / sequence
        self.velodyne = self.folder / "velodyne"
        if self.velodyne.exists() and any(self.velodyne.iterdir()):
            if not overwrite:
                raise DataError(self.folder, "already holds this sequence (pass --overwrite to replace it)")
            for old in self.velodyne.glob("*.bin"):
                old.unlink()
        self.velodyne.mkdir(parents=True, exist_ok=True)
        self.Tr = np.asarray(Tr, dtype=np.float64)
        write_calib(self.folder / "calib.txt", self.Tr, projections)
        self.times: list[float] = []
        self.poses_lidar: list[np.ndarray] = []

    def add(self, points: np.ndarray, timestamp: float, pose_lidar: np.ndarray | None = None) -> None:
        """Append one sweep (float32 [N, 4], LiDAR frame) and, optionally, its LiDAR-frame pose."""
        index = len(self.times)
        points = np.ascontiguousarray(points, dtype=np.float32)
        if points.ndim != 2 or points.shape[1] != 4:
            raise ValueError(f"sweep must be [N, 4], got {points.shape}")
        atomic.write_with(self.velodyne / f"{index:06d}.bin", lambda tmp: points.tofile(tmp))
        self.times.append(float(timestamp))
        if pose_lidar is not None:
            self.poses_lidar.append(np.asarray(pose_lidar, dtype=np.float64))

    def close(self) -> None:
        """Write times.txt and poses/NN.txt (camera-0 frame, as KITTI's ground truth)."""
        atomic.write_text(self.folder / "times.txt", "".join(f"{t:.6e}\n" for t in self.times))
        if self.poses_lidar:
            if len(self.poses_lidar) != len(self.times):
                raise ValueError("give a pose for every sweep or for none")
            write_kitti_poses(
                self.root / "poses" / f"{self.sequence}.txt", lidar_to_camera(np.stack(self.poses_lidar), self.Tr)
            )
