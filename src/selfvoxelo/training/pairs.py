"""Training pairs: sweeps (t - gap, t) of several sequences for each gap (consecutive and skip-one
by default), opened without ground truth, read on demand (in DataLoader workers), with a teacher's
motion of the pair where one is given (teacher.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..datasets import LidarSequence, open_dataset
from ..errors import DataError
from .teacher import TeacherTrajectories


def open_training_sequences(root: str | Path, names: list[str | None]) -> list[LidarSequence]:
    sequences = [open_dataset(root, name, ground_truth=False) for name in names]
    for seq in sequences:
        if len(seq) < 2:
            raise DataError(Path(root) / str(seq.name), f"holds {len(seq)} sweep(s); training needs at least 2")
    return sequences


class SweepPairs(torch.utils.data.Dataset):
    """Item k -> (sweep t-gap, sweep t, motion) for every gap in `gaps`: float32 [N, 4] arrays and
    the teacher's 4x4 motion x_t = M x_{t-gap}, its sweeps deskewed by it (None without a teacher)."""

    def __init__(
        self,
        sequences: list[LidarSequence],
        gaps: tuple[int, ...] = (1, 2),
        teacher: TeacherTrajectories | None = None,
    ):
        self.sequences = sequences
        self.teacher = teacher
        self.index = np.array(
            [(s, t - gap, t) for s, seq in enumerate(sequences) for gap in gaps for t in range(gap, len(seq))],
            dtype=np.int64,
        ).reshape(-1, 3)
        if len(self.index) == 0:
            raise DataError(sequences[0].name if sequences else "training data", "no sweep pairs to train on")

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        s, prev, curr = (int(i) for i in self.index[k])
        seq = self.sequences[s]
        if self.teacher is None:
            return seq[prev], seq[curr], None
        sweeps = (self.teacher.deskewed(s, i, seq[i]) for i in (prev, curr))
        return *sweeps, self.teacher.motion(s, prev, curr)
