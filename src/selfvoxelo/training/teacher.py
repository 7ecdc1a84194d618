"""A teacher trajectory: the motions of another odometry method on the training sweeps, as targets.

`selfvoxelo odometry` of any method (the scan-to-map back end, say) run on the training sequences
writes one KITTI poses file a sequence; no ground truth is read to make it. Given a folder of
those files (`NN.txt`; `train --teacher DIR`), L_tr and L_fs score the network against the teacher's
motion of each pair instead of ICP's correction of the network's own guess. A pair of any gap gets
its motion from the teacher's poses, so a network can learn to read steps that a local
registration cannot reach from the identity. Raw sweeps are deskewed with the teacher's motion, as
odometry deskews them with the last motion. Not in the paper.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..datasets import LidarSequence
from ..errors import DataError
from ..geometry import inverse_pose
from ..odometry.deskew import deskew
from ..odometry.method import NOMINAL_INTERVAL_S


def deskewed_by(seq: LidarSequence, poses: np.ndarray, index: int, points: np.ndarray) -> np.ndarray:
    """Sweep `index` of `seq` deskewed with the motion `poses` (LiDAR frame, one a sweep) give into
    it (out of it, for the first sweep); sweeps already compensated are returned as they are."""
    if not seq.raw_sweeps or len(seq) < 2:
        return points
    before, after = (index - 1, index) if index > 0 else (0, 1)
    interval = float(seq.timestamps[after] - seq.timestamps[before])
    motion = inverse_pose(poses[before]) @ poses[after]  # inv(T_before) T_after
    return deskew(points, motion, interval if interval > 0 else NOMINAL_INTERVAL_S)


class TeacherTrajectories:
    """Per training sequence, the teacher's LiDAR poses and the sweeps' times."""

    def __init__(self, folder: str | Path, sequences: list[LidarSequence]):
        folder = Path(folder)
        if not folder.is_dir():
            raise DataError(folder, "is not a folder of teacher trajectories (NN.txt, as odometry writes them)")
        self.poses = []
        for seq in sequences:
            path = folder / f"{seq.name}.txt"
            if not path.is_file():
                raise DataError(path, f"missing: the teacher's trajectory of training sequence {seq.name}")
            self.poses.append(seq.read_estimate(path))
        self.sequences = sequences

    def motion(self, s: int, prev: int, curr: int) -> np.ndarray:
        """4x4 M with x_curr = M x_prev (the network's convention) for sweeps `prev`, `curr` of sequence `s`."""
        poses = self.poses[s]
        return inverse_pose(poses[curr]) @ poses[prev]

    def deskewed(self, s: int, index: int, points: np.ndarray) -> np.ndarray:
        """Sweep `index` of sequence `s` deskewed with the teacher's motion (`deskewed_by`)."""
        return deskewed_by(self.sequences[s], self.poses[s], index, points)
