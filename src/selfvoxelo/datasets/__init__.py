"""Datasets: one class per layout, and `open_dataset` which guesses the layout from the path.

Every class is a `LidarSequence`: `len()`, `[i]` -> float32 [N, 4] (x, y, z, reflectance; LiDAR
frame), `.poses` (LiDAR-frame 4x4 ground truth or None), `.timestamps`, `.lidar_to_camera`.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import DataError
from .apollo import ApolloSouthBay, apollo_sequences, is_apollo_root
from .folder import PointCloudFolder, sweep_files
from .kitti import KittiOdometry, kitti_sequences, sequence_name
from .kitti_writer import KittiWriter
from .rosbag import RosBag, is_bag
from .sequence import LidarSequence, Scan

__all__ = [
    "ApolloSouthBay",
    "KittiOdometry",
    "KittiWriter",
    "LidarSequence",
    "PointCloudFolder",
    "RosBag",
    "Scan",
    "list_sequences",
    "open_dataset",
    "sequence_name",
]

LAYOUTS = (
    "a KITTI root (sequences/NN/velodyne), an Apollo-SouthBay root or sequence (pcds/), "
    "a folder of .bin/.pcd/.ply/.npy sweeps, or a ROS bag"
)


def _only(choices: list[str], path: Path, what: str) -> str:
    if len(choices) != 1:
        raise DataError(
            path, f"holds {len(choices)} {what} sequences ({', '.join(choices) or 'none'}); choose one with --sequence"
        )
    return choices[0]


def open_dataset(
    path: str | Path,
    sequence: str | int | None = None,
    *,
    topic: str | None = None,
    poses_file: str | Path | None = None,
    ground_truth: bool = True,
    vertical_correction_deg: float = 0.0,
) -> LidarSequence:
    """Open one sequence of whatever layout `path` holds.

    `sequence` names a KITTI sequence ("07" or 7) or an Apollo route/date path; it may be left out
    where the path holds exactly one. `topic` picks a bag's PointCloud2 topic; `poses_file` gives a
    folder's ground truth. With `ground_truth=False` no poses file is opened at all (training uses
    this: self-supervision never reads ground truth). `vertical_correction_deg` raises a KITTI
    layout's points (KittiOdometry); elsewhere it is refused.
    """
    path = Path(path)
    if not path.exists():
        raise DataError(path, "no such file or folder")
    kitti = (path / "sequences").is_dir() or ((path / "velodyne").is_dir() and path.parent.name == "sequences")
    if vertical_correction_deg and not kitti:
        raise DataError(path, "the vertical-angle correction applies to KITTI-layout sweeps only")
    if is_bag(path):
        return RosBag(path, topic=topic)
    if topic is not None:
        raise DataError(path, f"--topic {topic}: only a bag has topics, and this is not one")
    if path.is_file():
        raise DataError(path, f"is a single file; expected {LAYOUTS}")
    if (path / "sequences").is_dir():
        name = str(sequence) if sequence is not None else _only(kitti_sequences(path), path, "KITTI")
        return KittiOdometry(path, name, ground_truth, vertical_correction_deg)
    if (path / "velodyne").is_dir() and path.parent.name == "sequences":
        if sequence is not None and f"{int(sequence):02d}" != path.name:
            raise DataError(path, f"is sequence {path.name}, not {sequence}")
        return KittiOdometry(path.parent.parent, path.name, ground_truth, vertical_correction_deg)
    if is_apollo_root(path):
        name = str(sequence) if sequence is not None else _only(apollo_sequences(path), path, "Apollo-SouthBay")
        return ApolloSouthBay(path, name, ground_truth)
    if (path / "pcds").is_dir():
        return ApolloSouthBay(path, ground_truth=ground_truth)
    if sweep_files(path):
        return PointCloudFolder(path, poses_file=poses_file, ground_truth=ground_truth)
    raise DataError(path, f"no loader recognises this folder; expected {LAYOUTS}")


def list_sequences(path: str | Path) -> list[str]:
    """Sequence names under a KITTI or Apollo root (empty for single-sequence layouts)."""
    path = Path(path)
    if (path / "sequences").is_dir():
        return kitti_sequences(path)
    if is_apollo_root(path):
        return apollo_sequences(path)
    return []
