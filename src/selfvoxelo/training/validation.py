"""Validation on a held-out sequence: the KITTI metric (t_rel) where it has ground truth and is
long enough for 100 m segments, else the mean per-frame translation error, and without ground
truth the self-supervised loss with every uncertainty weight at its initial s = 0. The learnt s
would not do: u(l) = exp(-s) l + s is mostly s itself (s ~ -1 against l ~ 1e-4), and s falls as
training goes on, so the trained objective falls whatever the net does. Lower is better; best.pt
keeps the lowest."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..config import Config
from ..datasets import open_dataset
from ..losses import SelfSupervisedLoss
from ..odometry.network import NetworkOdometry
from ..odometry.pipeline import OdometryPipeline
from ..odometry.results import score as score_result
from ..preprocess import voxelize_sweeps
from .objective_module import SelfSupervisedModel


class Validator:
    def __init__(self, data: str | Path, sequence: str, config: Config, device: torch.device):
        self.sequence = open_dataset(data, sequence)
        self.name = self.sequence.name
        self.config = config
        self.device = device
        self.frames = range(0, min(len(self.sequence), config.train.validation_frames))

    @torch.no_grad()
    def score(self, model) -> tuple[float, str]:
        """(score, one-line summary) of a SelfSupervisedModel's network (and loss, without ground truth)."""
        if self.sequence.poses is None:
            loss = self._loss(model)
            return loss, f"self-supervised loss {loss:.5g} (fixed weights; no ground truth)"
        method = NetworkOdometry(model=model.net, device=str(self.device))
        result = OdometryPipeline(self.sequence, method, self.frames, progress=False).run()
        metrics = score_result(result)["sequences"][self.name]
        if metrics["segments"]:
            return metrics["t_rel"], f"t_rel {metrics['t_rel']:.2f} %, r_rel {metrics['r_rel']:.2f} deg/100m over {len(self.frames)} frames"
        return metrics["rpe_m"], f"per-frame translation error {metrics['rpe_m'] * 100:.1f} cm over {len(self.frames)} frames"

    def _loss(self, model, pairs: int = 20) -> float:
        fixed = SelfSupervisedLoss(self.config.loss).to(self.device)  # s = 0: u(l) = l
        scored = SelfSupervisedModel(model.net, fixed)
        values = []
        for t in np.linspace(1, len(self.frames) - 1, num=min(pairs, len(self.frames) - 1)).astype(int):
            prev = voxelize_sweeps([self.sequence[int(t) - 1]], self.config.preprocess, self.device)
            curr = voxelize_sweeps([self.sequence[int(t)]], self.config.preprocess, self.device)
            values.append(float(scored(prev, curr)["total"]))
        return float(np.mean(values))
