"""A training run's log: `log.csv` (one row per step) and, with the `[tb]` extra, TensorBoard scalars."""

from __future__ import annotations

import csv
from pathlib import Path

from .. import atomic
from ..errors import log
from ..extras import installed

LOSS_TERMS = ("total", "sr", "eu", "ra", "tr", "fs")
# The learnt uncertainty weights s of u(l) = exp(-s) l + s: logged because their equilibrium,
# s = log l, is far off, and how far they got in a run sets how strongly each residual pulls.
WEIGHT_TERMS = ("s_alpha", "s_beta")


class TrainingLog:
    """A resumed run drops the rows past its step, so its log reads as one uninterrupted run."""

    COLUMNS = ("step", "epoch", "lr", *LOSS_TERMS, *WEIGHT_TERMS, "pairs_per_s", "elapsed_s")

    def __init__(self, out: Path, resume_step: int):
        self.path = out / "log.csv"
        rows = []
        if resume_step and self.path.is_file():
            with open(self.path) as f:
                rows = [r for r in csv.DictReader(f) if int(r["step"]) <= resume_step]

        def write(path: Path) -> None:  # atomically: a kill here must not lose the run's history
            with open(path, "w", newline="") as f:
                writer = csv.DictWriter(f, self.COLUMNS)
                writer.writeheader()
                writer.writerows(rows)

        atomic.write_with(self.path, write)
        self.file = open(self.path, "a", newline="")
        self.writer = csv.DictWriter(self.file, self.COLUMNS)
        self.tensorboard = None
        if installed("tensorboard"):
            from torch.utils.tensorboard import SummaryWriter

            self.tensorboard = SummaryWriter(str(out / "tb"), purge_step=resume_step + 1 if resume_step else None)
        else:
            log.info("log.csv only: TensorBoard events need pip install 'selfvoxelo[tb]'")

    def add(self, state: dict, lr: float, values: dict, pairs_per_s: float) -> None:
        row = {
            "step": state["step"],
            "epoch": state["epoch"],
            "lr": f"{lr:.6g}",
            "pairs_per_s": f"{pairs_per_s:.3f}",
            "elapsed_s": f"{state['elapsed_s']:.2f}",
        }
        row.update({k: f"{v:.8g}" for k, v in values.items()})
        self.writer.writerow(row)
        self.file.flush()
        if self.tensorboard is None:
            return
        for k, v in values.items():
            self.tensorboard.add_scalar(f"{'uncertainty' if k in WEIGHT_TERMS else 'loss'}/{k}", v, state["step"])
        self.tensorboard.add_scalar("train/lr", lr, state["step"])
        self.tensorboard.add_scalar("train/pairs_per_s", pairs_per_s, state["step"])

    def close(self) -> None:
        self.file.close()
        if self.tensorboard is not None:
            self.tensorboard.close()
