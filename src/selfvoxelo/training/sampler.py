"""A resumable, shardable order of training pairs.

Epoch e's order is a permutation seeded by (seed, e); rank r of w takes every w-th item of it (the
last size % w items left out, so that every rank has as many batches and their collectives pair
up to the epoch's end), and a resumed run skips the items it has already trained on. Each item
carries its epoch, so the augmentation of a pair (seeded by seed, epoch, item) is the same in any
worker and after a resume.
"""

from __future__ import annotations

import numpy as np
import torch


class ResumableSampler(torch.utils.data.Sampler):
    def __init__(self, size: int, seed: int, rank: int = 0, world_size: int = 1):
        self.size = size
        self.seed = seed
        self.rank = rank
        self.world_size = world_size
        self.epoch = 0
        self.skip = 0

    def per_rank(self) -> int:
        return self.size // self.world_size

    def set_position(self, epoch: int, skip: int) -> None:
        """Start epoch `epoch` after its first `skip` items of this rank."""
        self.epoch, self.skip = epoch, skip

    def __len__(self) -> int:
        return self.per_rank() - self.skip

    def __iter__(self):
        order = np.random.default_rng([self.seed, self.epoch]).permutation(self.size)
        order = order[: self.per_rank() * self.world_size][self.rank :: self.world_size]
        for k in order[self.skip :]:
            yield (self.epoch, int(k))
