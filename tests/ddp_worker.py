"""Run by test_training.py under `torch.distributed.run`: trains a few steps with gloo, then each
rank saves its network weights so the test can compare them."""

import sys
from pathlib import Path

import torch

from selfvoxelo.config import load_config
from selfvoxelo.model.network import SelfVoxeLONet
from selfvoxelo.training import Trainer


def main(config_path: str, data: str, out: str) -> None:
    torch.set_num_threads(1)
    config = load_config(config_path)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    trainer = Trainer(config, data, ["00"], out / "run", max_steps=3, progress=False)
    rank = trainer.dist.rank
    if rank == 0:
        torch.manual_seed(config.train.seed)
        torch.save(dict(SelfVoxeLONet(config).named_parameters()), out / "initial.pt")
    trainer.run()
    # Parameters, not buffers: batch-norm running statistics are each rank's own, as in any DDP run.
    torch.save(dict(trainer.model.net.named_parameters()), out / f"rank{rank}.pt")


if __name__ == "__main__":
    main(*sys.argv[1:4])
