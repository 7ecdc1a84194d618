"""Training pairs: consecutive sweeps (t-1, t) and skip-one pairs (t-2, t) of several sequences,
opened without ground truth, read on demand (in DataLoader workers)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..datasets import LidarSequence, open_dataset
from ..errors import DataError


def open_training_sequences(root: str | Path, names: list[str | None]) -> list[LidarSequence]:
    sequences = [open_dataset(root, name, ground_truth=False) for name in names]
    for seq in sequences:
        if len(seq) < 2:
            raise DataError(Path(root) / str(seq.name), f"holds {len(seq)} sweep(s); training needs at least 2")
    return sequences


class SweepPairs(torch.utils.data.Dataset):
    """Item k -> (sweep t-gap, sweep t) as float32 [N, 4] arrays, for every gap in `gaps`."""

    def __init__(self, sequences: list[LidarSequence], gaps: tuple[int, ...] = (1, 2)):
        self.sequences = sequences
        self.index = np.array(
            [(s, t - gap, t) for s, seq in enumerate(sequences) for gap in gaps for t in range(gap, len(seq))],
            dtype=np.int64,
        ).reshape(-1, 3)
        if len(self.index) == 0:
            raise DataError(sequences[0].name if sequences else "training data", "no sweep pairs to train on")

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        s, prev, curr = self.index[k]
        seq = self.sequences[s]
        return seq[int(prev)], seq[int(curr)]
