"""The processes of a training run: rank, world size and the process group, from torchrun's
environment (a single process otherwise)."""

from __future__ import annotations

import os

import torch


class Distributed:
    def __init__(self, device: torch.device):
        self.world_size = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.active = self.world_size > 1
        if self.active and not torch.distributed.is_initialized():
            backend = "nccl" if device.type == "cuda" else "gloo"
            torch.distributed.init_process_group(backend)

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def any(self, flag: bool, device: torch.device) -> bool:
        """True on every rank when any rank says True (to stop together)."""
        if not self.active:
            return flag
        value = torch.tensor([1.0 if flag else 0.0], device=device)
        torch.distributed.all_reduce(value)
        return bool(value.item() > 0)

    def min(self, value: int, device: torch.device) -> int:
        """The smallest of every rank's value (to agree on a plan)."""
        if not self.active:
            return value
        tensor = torch.tensor([value], device=device)
        torch.distributed.all_reduce(tensor, op=torch.distributed.ReduceOp.MIN)
        return int(tensor.item())

    def barrier(self) -> None:
        if self.active:
            torch.distributed.barrier()
