"""From pair indices to network input: read both sweeps, augment, preprocess (normals, voxels),
collate into two VoxelBatches and the teacher's motions (training/teacher.py) where there is a
teacher. Runs in DataLoader workers, on the CPU."""

from __future__ import annotations

import signal

import numpy as np
import torch

from ..errors import SelfVoxeLOError
from ..preprocess import VoxelBatch, grid_of, preprocess_sweep
from .augment import augment_pair
from .pairs import SweepPairs


class PreprocessedPairs(torch.utils.data.Dataset):
    """Item (epoch, k) -> (Voxels of sweep t-gap, Voxels of sweep t, teacher's 4x4 motion or None),
    augmented by an RNG seeded from (seed, epoch, k) so the result does not depend on which worker
    made it."""

    def __init__(self, pairs: SweepPairs, preprocess, train):
        self.pairs = pairs
        self.preprocess = preprocess
        self.train = train  # TrainConfig: the seed and the augmentation

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, item):
        epoch, k = item
        try:
            prev, curr, motion = self.pairs[k]
            rng = np.random.default_rng([self.train.seed, epoch, k])
            prev, curr, motion = augment_pair(prev, curr, rng, self.train, motion)
            return (
                preprocess_sweep(torch.from_numpy(prev), self.preprocess),
                preprocess_sweep(torch.from_numpy(curr), self.preprocess),
                motion,
            )
        except SelfVoxeLOError as error:  # handed back, not raised: see raise_worker_errors
            return error


class CollatePairs:
    def __init__(self, preprocess):
        self.grid = grid_of(preprocess)

    def __call__(self, items) -> tuple[VoxelBatch, VoxelBatch, torch.Tensor | None] | SelfVoxeLOError:
        """Both sweeps' batches and the teacher's motions [B, 4, 4] float32 (None without a teacher)."""
        for item in items:
            if isinstance(item, SelfVoxeLOError):
                return item
        motions = [m for _, _, m in items]
        teacher = None if motions[0] is None else torch.from_numpy(np.stack(motions)).float()
        return (
            VoxelBatch.collate([p for p, _, _ in items], self.grid),
            VoxelBatch.collate([c for _, c, _ in items], self.grid),
            teacher,
        )


def raise_worker_errors(batches):
    """The batches, raising here an error a worker met reading a sweep (a truncated file, say). A
    DataLoader re-raises a worker's own exceptions as a traceback-laden RuntimeError, so the
    workers hand them back as values instead and the user gets their one line."""
    for batch in batches:
        if isinstance(batch, SelfVoxeLOError):
            raise batch
        yield batch


def worker_init(_worker_id: int) -> None:
    # Workers preprocess one pair at a time; more threads each would only fight the training step.
    torch.set_num_threads(1)
    # Ctrl-C reaches the whole process group: the main process checkpoints and stops its workers;
    # a worker that died of it first would end the run in "DataLoader worker exited unexpectedly".
    signal.signal(signal.SIGINT, signal.SIG_IGN)
