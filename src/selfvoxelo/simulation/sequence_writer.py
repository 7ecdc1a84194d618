"""Write simulated sequences in the KITTI odometry layout, sweep by sweep (memory stays flat).

`ROOT/sequences/NN/velodyne/NNNNNN.bin` (float32 x, y, z, reflectance in the LiDAR frame),
`calib.txt` (KITTI's P0-P3 and Tr of the 2011_10_03 drives, so poses convert exactly as on KITTI),
`times.txt` (10 Hz) and `ROOT/poses/NN.txt` (camera-0 frame, first pose the identity), so the
official devkit and `open_dataset` read a simulated sequence unchanged. Optional beside them:

- `sequences/NN/point_times/NNNNNN.npy` (with raw, distorted sweeps): float32 [N], each point's firing
  time in seconds relative to the sweep's entry in times.txt, in the order of the .bin's points;
- `sequences/NN/labels/NNNNNN.label`: uint32 [N], SemanticKITTI layout (label | instance << 16;
  moving agents carry the moving-* labels 252-258 and an instance id).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import atomic
from ..datasets import KittiWriter
from ..errors import DataError
from .simulator import SequenceSimulator, SimulationConfig

POINT_TIMES = "point_times"
LABELS = "labels"

# KITTI odometry calib.txt of the 2011_10_03 drives (sequence 00): Tr maps velodyne into camera 0
_KITTI_TR = np.array(
    [
        [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
        [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
        [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


def _orthonormal(T: np.ndarray) -> np.ndarray:
    """The nearest rigid transform: KITTI's printed Tr is a rotation to ~1e-8 only, and an exact one
    makes the first camera pose exactly the identity after the LiDAR -> camera conversion."""
    U, _, Vt = np.linalg.svd(T[:3, :3])
    out = T.copy()
    out[:3, :3] = U @ Vt
    return out


KITTI_TR = _orthonormal(_KITTI_TR)
_FOCAL, _CX, _CY = 7.188560000000e02, 6.071928000000e02, 1.852157000000e02
KITTI_PROJECTIONS = {
    name: np.array([[_FOCAL, 0.0, _CX, tx], [0.0, _FOCAL, _CY, ty], [0.0, 0.0, 1.0, tz]])
    for name, (tx, ty, tz) in {
        "P0": (0.0, 0.0, 0.0),
        "P1": (-3.861448000000e02, 0.0, 0.0),
        "P2": (4.538225000000e01, -1.130887000000e-01, 3.779761000000e-03),
        "P3": (-3.372877000000e02, 2.369057000000e00, 4.915215000000e-03),
    }.items()
}


@dataclass
class SequenceSummary:
    name: str
    frames: int
    mean_points: float
    path_length: float
    seconds: float
    sweep_stages: list[dict[str, float]]  # seconds per stage of each sweep (a few floats each)


def sequence_folder(root: Path, name: str) -> Path:
    return Path(root) / "sequences" / name


def refuse_existing(root: Path, names: list[str], overwrite: bool) -> None:
    """Fail before anything is written if a sequence is already there (unless overwriting)."""
    if overwrite:
        return
    for name in names:
        velodyne = sequence_folder(root, name) / "velodyne"
        if velodyne.is_dir() and any(velodyne.iterdir()):
            raise DataError(sequence_folder(root, name), "already holds this sequence (pass --overwrite to replace it)")


def _clear(folder: Path, pattern: str) -> None:
    if folder.is_dir():
        for old in folder.glob(pattern):
            old.unlink()


def _save_npy(path: Path, array: np.ndarray) -> None:
    with open(path, "wb") as f:  # a file object: np.save would append .npy to the temporary name
        np.save(f, array)


def write_sequence(
    root: Path,
    name: str,
    frames: int,
    seed: int,
    config: SimulationConfig,
    overwrite: bool = False,
    labels: bool = False,
    progress: Callable[[int], None] | None = None,
    workers: int = 2,
) -> SequenceSummary:
    """Simulate sequence `name` (digits) and write it under `root` (`workers` sweeps in flight)."""
    start = time.perf_counter()
    simulator = SequenceSimulator(seed, int(name), frames, config)
    writer = KittiWriter(root, name, KITTI_TR, KITTI_PROJECTIONS, overwrite=overwrite)
    folder = sequence_folder(root, name)
    times_dir, labels_dir = folder / POINT_TIMES, folder / LABELS
    _clear(times_dir, "*.npy")
    _clear(labels_dir, "*.label")
    if not config.sensor.raw and times_dir.is_dir():
        times_dir.rmdir()  # a compensated sequence has no point times: readers take the folder for raw sweeps
    total_points, stage_records = 0, []
    for index, sweep in enumerate(simulator.sweeps(workers=workers)):
        started = time.perf_counter()
        writer.add(sweep.points, float(simulator.times[index] - simulator.times[0]), sweep.pose)
        if config.sensor.raw:
            atomic.write_with(times_dir / f"{index:06d}.npy", lambda tmp: _save_npy(tmp, sweep.times))
        if labels:
            atomic.write_with(labels_dir / f"{index:06d}.label", lambda tmp: sweep.labels.tofile(tmp))
        stage_records.append({**sweep.stages, "write": time.perf_counter() - started})
        total_points += len(sweep.points)
        if progress:
            progress(1)
    writer.close()
    positions = simulator.poses[:, :3, 3]
    return SequenceSummary(
        name=name,
        frames=frames,
        mean_points=total_points / frames,
        path_length=float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum()),
        seconds=time.perf_counter() - start,
        sweep_stages=stage_records,
    )
