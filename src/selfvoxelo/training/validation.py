"""Validation on a held-out sequence, ranking checkpoints for best.pt (lower is better), by
`train.validation_score`:

- t_rel: the KITTI metric where the sequence has poses and is long enough for 100 m segments, else
  the mean per-frame translation error.
- icp_drift (no ground truth read): the drift, in %, that the mean of point-to-plane ICP's
  corrections of the net's motions would make over a 450 m segment (evaluation/icp_agreement.py).
  A net's drift is mostly a heading bias, which ICP sees and the losses hardly do (docs/findings.md).
- loss (no ground truth read): the self-supervised loss with every uncertainty weight at its initial
  s = 0. The learnt s would not do: u(l) = exp(-s) l + s is mostly s itself, and s falls as
  training goes on, so the trained objective falls whatever the net does.
- auto: t_rel where the sequence has poses, else icp_drift.
"""

from __future__ import annotations

import contextlib
import math
import time
from pathlib import Path

import numpy as np
import torch

from ..config import Config
from ..datasets import open_dataset
from ..errors import ConfigError, log
from ..evaluation.icp_agreement import icp_correction, systematic_drift
from ..losses import SelfSupervisedLoss
from ..odometry.method import RegistrationFailed, Runtime
from ..odometry.network import NetworkOdometry
from ..odometry.pipeline import OdometryPipeline
from ..odometry.results import score as score_result
from ..odometry.timing import StageTimer
from ..preprocess import voxelize_sweeps
from .objective_module import SelfSupervisedModel


class Validator:
    def __init__(self, data: str | Path, sequence: str, config: Config, device: torch.device):
        kind = config.train.validation_score
        self.sequence = open_dataset(data, sequence, ground_truth=kind in ("auto", "t_rel"))
        self.name = self.sequence.name
        if kind == "t_rel" and self.sequence.poses is None:
            raise ConfigError(
                f"--val-sequence {sequence}: train.validation_score t_rel needs the sequence's poses, "
                f"and {self.name} has none (icp_drift and loss need none)"
            )
        if kind == "auto":
            kind = "t_rel" if self.sequence.poses is not None else "icp_drift"
        self.kind = kind
        self.config = config
        self.device = device
        self.frames = range(0, min(len(self.sequence), config.train.validation_frames))
        if len(self.frames) < 2:
            raise ConfigError(
                f"--val-sequence {sequence}: {self.name} has {len(self.frames)} sweep(s); validation needs a pair"
            )
        count = min(config.train.validation_pairs, len(self.frames) - 1)
        self.pair_ends = np.unique(np.linspace(1, len(self.frames) - 1, num=count).astype(int)).tolist()

    @torch.no_grad()
    def score(self, model) -> tuple[float, str]:
        """(score, one-line summary) of a SelfSupervisedModel's network (and loss)."""
        if self.kind == "icp_drift":
            return self._icp_drift(model)
        if self.kind == "loss":
            loss = self._loss(model)
            return (
                loss,
                f"self-supervised loss {loss:.5g} at fixed weights over {len(self.pair_ends)} pairs (no ground truth)",
            )
        method = NetworkOdometry(net=model.net, runtime=Runtime(device=str(self.device)))
        result = OdometryPipeline(self.sequence, method, self.frames, progress=False).run()
        metrics = score_result(result)["sequences"][self.name]
        if metrics["segments"]:
            return metrics[
                "t_rel"
            ], f"t_rel {metrics['t_rel']:.2f} %, r_rel {metrics['r_rel']:.2f} deg/100m over {len(self.frames)} frames"
        return metrics[
            "rpe_m"
        ], f"per-frame translation error {metrics['rpe_m'] * 100:.1f} cm over {len(self.frames)} frames"

    def _icp_drift(self, model) -> tuple[float, str]:
        method = NetworkOdometry(net=model.net, runtime=Runtime(device=str(self.device)))
        timer = StageTimer()
        corrections = []
        for t in self.pair_ends:
            try:
                motion, prev, curr = method.pair_motion(self.sequence[t - 1], self.sequence[t], timer)
            except RegistrationFailed:  # a sweep with hardly any voxels in the grid says nothing
                continue
            corrections.append(icp_correction(prev.points, curr.points, curr.normals, motion))
        if not corrections:
            return math.inf, f"no pair of {self.name} had enough voxels to score"
        drift = systematic_drift(corrections)
        heading = float(np.mean([c.yaw_deg for c in corrections]))
        bias = 100 * np.linalg.norm(np.mean([c.translation for c in corrections], axis=0))
        return drift, (
            f"drift {drift:.2f} % from ICP's corrections (heading {heading:+.4f} deg and "
            f"translation {bias:.1f} cm a frame) over {len(corrections)} pairs (no ground truth)"
        )

    def _loss(self, model) -> float:
        fixed = SelfSupervisedLoss(self.config.loss).to(self.device)  # s = 0: u(l) = l
        scored = SelfSupervisedModel(model.net, fixed)
        values = []
        for t in self.pair_ends:
            prev = voxelize_sweeps([self.sequence[t - 1]], self.config.preprocess, self.device)
            curr = voxelize_sweeps([self.sequence[t]], self.config.preprocess, self.device)
            values.append(float(scored(prev, curr)["total"]))
        return float(np.mean(values))


class Validations:
    """When a run validates: it scores the held-out sequence (rank 0), keeps best.pt by the score
    (without a validator best.pt follows last.pt), and times itself on every rank for the budget."""

    def __init__(self, validator: Validator | None, dist, save_best):
        self.validator = validator
        self.dist = dist
        self.save_best = save_best  # state -> None: writes best.pt
        self.total_s, self.last_s = 0.0, None

    def __call__(self, state: dict, model, average, why: str) -> None:
        began = time.perf_counter()
        if self.dist.is_main:
            self._score_and_keep_best(state, model, average, why)
        self.dist.barrier()
        self.last_s = time.perf_counter() - began
        self.total_s += self.last_s

    def _score_and_keep_best(self, state: dict, model, average, why: str) -> None:
        if self.validator is None:
            self.save_best(state)
            return
        model.eval()
        with average.swapped_into(model.net) if average else contextlib.nullcontext():
            score, summary = self.validator.score(model)
        model.train()
        log.info("validation (%s) on %s: %s", why, self.validator.name, summary)
        if state["best_score"] is None or score < state["best_score"]:
            state["best_score"] = score
            self.save_best(state)
