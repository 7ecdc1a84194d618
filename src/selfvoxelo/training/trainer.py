"""The self-supervised training loop. It never reads a ground-truth pose: training sequences are
opened with `ground_truth=False`; only validation, on a held-out sequence, may score against one.

RUN/ holds `config.yaml`, `checkpoints/{last,best}.pt` (atomic: write, then rename), `log.csv` and
TensorBoard events under `tb/`. `resume=True` continues from last.pt with the model, optimiser,
scheduler, loss weights, data position and step (and the weights' moving average), so on the CPU
the loss curve is the same as an uninterrupted run. `init_from=CHECKPOINT` fine-tunes instead: a
new run (step 0, its own schedule and optimiser) that starts from another run's network and loss
weights. Under `torchrun` each rank trains on its own shard of pairs with DistributedDataParallel
(NCCL on GPUs, gloo on CPUs); rank 0 alone writes.

The loop is short; its collaborators each do one thing: `RunCheckpoints` (last.pt, best.pt, resume,
fine-tune), `BudgetPlanner` (the schedule fitted to `--minutes`), `Validations` (scores and best.pt),
`NonFiniteSteps`, `TrainingLog`, `StopRequest` and `Distributed`.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from tqdm import tqdm

from .. import atomic
from ..config import Config
from ..devices import torch_device
from ..errors import ConfigError, log
from ..losses import SelfSupervisedLoss
from ..model.network import SelfVoxeLONet
from ..threads import ThreadPolicy
from .batches import CollatePairs, PreprocessedPairs, raise_worker_errors, worker_init
from .budget import BudgetPlanner
from .distributed import Distributed
from .log import LOSS_TERMS, WEIGHT_TERMS, TrainingLog
from .nonfinite import NonFiniteSteps
from .objective_module import SelfSupervisedModel
from .pairs import SweepPairs, open_training_sequences
from .run_checkpoints import RunCheckpoints
from .sampler import ResumableSampler
from .stop import StopRequest
from .teacher import TeacherTrajectories
from .validation import Validations, Validator
from .weight_average import WeightAverage


@dataclass
class TrainSummary:
    steps: int
    interrupted: bool
    elapsed_s: float
    best_score: float | None
    last: Path
    best: Path


class Trainer:
    def __init__(
        self,
        config: Config,
        data: str | Path,
        sequences: list[str | None],
        out: str | Path,
        max_steps: int | None = None,
        minutes: float | None = None,
        resume: bool = False,
        device: str = "cpu",
        validation: str | None = None,
        progress: bool = True,
        init_from: str | Path | None = None,
        thread_policy: ThreadPolicy | None = None,
        teacher: str | Path | None = None,
    ):
        self.config = config
        self.train_cfg = config.train
        self.out = Path(out)
        self.device = torch_device(device)
        if self.device.type == "cuda":
            local = int(os.environ.get("LOCAL_RANK", self.device.index or 0))  # torchrun sets it
            self.device = torch.device("cuda", local)
            torch.cuda.set_device(self.device)
        self.dist = Distributed(self.device)
        self.resume = resume
        self.thread_policy = thread_policy
        self.progress = progress and self.dist.is_main
        self.checkpoints = RunCheckpoints(self.out, resume, init_from)
        self.last_path, self.best_path = self.checkpoints.last, self.checkpoints.best
        self.max_steps = self.checkpoints.scheduled_steps(max_steps, self.train_cfg.max_steps)
        self.run_record = {"data": str(data), "sequences": [str(s) for s in sequences], "config": config.name}
        if init_from:
            self.run_record["init_from"] = str(init_from)
        if teacher:
            self.run_record["teacher"] = str(teacher)
        training_sequences = open_training_sequences(data, sequences)
        trajectories = TeacherTrajectories(teacher, training_sequences) if teacher else None
        self.pairs = SweepPairs(training_sequences, tuple(self.train_cfg.gaps), trajectories)
        if len(self.pairs) < self.train_cfg.batch_size * self.dist.world_size:
            raise ConfigError(
                f"{data}: {len(self.pairs)} training pairs, fewer than one batch "
                f"({self.train_cfg.batch_size} pairs x {self.dist.world_size} rank(s))"
            )
        # --minutes without --max-steps: the schedule's length follows the measured rate (budget.py)
        self.budget = BudgetPlanner(minutes, bool(minutes and not max_steps), self.train_cfg, self.dist, self.device)
        self.validator = Validator(data, validation, config, self.device) if validation else None
        if self.validator and self.validator.name in [seq.name for seq in self.pairs.sequences]:
            raise ConfigError(
                f"--val-sequence {validation}: sequence {self.validator.name} is also trained on; "
                "validation needs a held-out sequence"
            )

    def _build(self):
        torch.manual_seed(self.train_cfg.seed)
        net = SelfVoxeLONet(self.config).to(self.device)
        loss = SelfSupervisedLoss(self.config.loss).to(self.device)
        model = SelfSupervisedModel(net, loss)
        wrapped = model
        if self.dist.active:
            ids = [self.device.index] if self.device.type == "cuda" else None
            wrapped = torch.nn.parallel.DistributedDataParallel(model, device_ids=ids, find_unused_parameters=True)
        cfg = self.train_cfg
        # The uncertainty weights get their own rate and no decay: decay would pull s towards 0.
        optimizer = torch.optim.AdamW(
            [
                {"params": net.parameters(), "lr": cfg.lr, "weight_decay": cfg.weight_decay},
                {"params": loss.parameters(), "lr": cfg.uncertainty_lr, "weight_decay": 0.0},
            ]
        )
        return model, wrapped, optimizer, self.budget.scheduler(optimizer, self.max_steps)

    def _loader(self, sampler: ResumableSampler):
        cfg = self.train_cfg
        dataset = PreprocessedPairs(self.pairs, self.config.preprocess, cfg)
        return torch.utils.data.DataLoader(
            dataset,
            batch_size=cfg.batch_size,
            sampler=sampler,
            drop_last=True,
            num_workers=cfg.workers,
            collate_fn=CollatePairs(self.config.preprocess),
            worker_init_fn=worker_init,
            persistent_workers=False,
        )

    def _weight_average(self, net) -> WeightAverage | None:
        """The weights' moving average (`train.ema_decay`) as the resumed checkpoint left it; a run
        begun without one averages from the weights it has now."""
        if not self.train_cfg.ema_decay:
            return None
        average = WeightAverage(net, self.train_cfg.ema_decay)
        resumed = self.checkpoints.resume_state
        if resumed is not None and "average" in resumed:
            average.load_state_dict(resumed["average"])
        return average

    def _begin(self, model, optimizer, scheduler) -> dict:
        state = {"step": 0, "epoch": 0, "position": 0, "elapsed_s": 0.0, "best_score": None}
        state["total_steps"] = self.max_steps
        if self.resume:
            state = self.checkpoints.restore(model, optimizer, scheduler, self.config)
            if state["step"] >= self.max_steps:
                log.info("training already reached %d steps", state["step"])
        elif self.checkpoints.init_state is not None:
            self.checkpoints.start_from(model, self.config)
        if self.dist.is_main:
            self.out.mkdir(parents=True, exist_ok=True)
            atomic.write_text(self.out / "config.yaml", self.config.to_yaml())
        return state

    def run(self) -> TrainSummary:
        model, wrapped, optimizer, scheduler = self._build()
        self.model = model
        state = self._begin(model, optimizer, scheduler)
        average = self._weight_average(model.net)

        def save(path: Path, state: dict) -> None:
            self.checkpoints.save(path, model, optimizer, scheduler, state, self.run_record, average)

        validate = Validations(self.validator, self.dist, lambda s: save(self.best_path, s))
        logger = TrainingLog(self.out, resume_step=state["step"]) if self.dist.is_main else None
        sampler = ResumableSampler(len(self.pairs), self.train_cfg.seed, self.dist.rank, self.dist.world_size)
        batches_per_epoch = sampler.per_rank() // self.train_cfg.batch_size
        nonfinite = NonFiniteSteps(self.last_path)
        stop = StopRequest()
        bar = tqdm(
            total=self.max_steps, initial=state["step"], unit="step", disable=not self.progress, dynamic_ncols=True
        )
        start = time.perf_counter() - state["elapsed_s"]
        self._saved_at = start + state["elapsed_s"]  # the same reading of the clock
        self.budget.begin(state, scheduler)
        if self.budget.replan_at and self.validator and self.train_cfg.validate_every:
            validate(state, model, average, why="start")  # timed for the plan
        model.train()
        try:
            while state["step"] < self.max_steps:
                sampler.set_position(state["epoch"], state["position"] * self.train_cfg.batch_size)
                tick = time.perf_counter()
                for prev, curr, teacher in raise_worker_errors(self._loader(sampler)):
                    if self.thread_policy is not None:
                        self.thread_policy.poll()
                    losses = self._step(wrapped, model, optimizer, average, nonfinite, (prev, curr, teacher), state)
                    scheduler.step()
                    state["step"] += 1
                    state["position"] += 1
                    now = time.perf_counter()
                    state["elapsed_s"] = now - start
                    scheduler = self.budget.after_step(state, optimizer, scheduler, validate)
                    self.max_steps = bar.total = state["total_steps"]
                    pairs_per_s = self.train_cfg.batch_size * self.dist.world_size / max(now - tick, 1e-9)
                    tick = now
                    self._report(losses, state, scheduler, pairs_per_s, logger, bar)
                    if self.dist.is_main and self._checkpoint_due(state["step"], now):
                        save(self.last_path, state)
                    if self.train_cfg.validate_every and state["step"] % self.train_cfg.validate_every == 0:
                        validate(state, model, average, why=f"step {state['step']}")
                    out_of_time = self.budget.out_of_time(state)
                    if self.dist.any(out_of_time or stop.requested, self.device) or state["step"] >= self.max_steps:
                        break
                else:  # the epoch ran to its end
                    state["epoch"] += 1
                    state["position"] = 0
                    validate(state, model, average, why=f"epoch {state['epoch']}")
                    continue
                if state["position"] >= batches_per_epoch:
                    state["epoch"] += 1
                    state["position"] = 0
                if stop.requested:
                    break
                if self.budget.out_of_time(state):
                    log.info("time budget of %.1f min reached at step %d", self.budget.minutes, state["step"])
                    break
        finally:
            bar.close()
            stop.restore()
            if logger:  # also when the run fails: what was logged stays readable
                logger.close()
        if stop.requested:
            log.warning("interrupted at step %d; saving %s (continue with --resume)", state["step"], self.last_path)
        if self.dist.is_main:
            save(self.last_path, state)
        if not stop.requested:
            validate(state, model, average, why="end of training")
        self.dist.barrier()
        return TrainSummary(
            state["step"], stop.requested, state["elapsed_s"], state["best_score"], self.last_path, self.best_path
        )

    def _checkpoint_due(self, step: int, now: float) -> bool:
        """Every `checkpoint_every` steps, and `checkpoint_minutes` after the last write (`now` and
        the last write on the loop's clock)."""
        cfg = self.train_cfg
        due = step % cfg.checkpoint_every == 0
        due = due or (cfg.checkpoint_minutes > 0 and now - self._saved_at >= 60 * cfg.checkpoint_minutes)
        if due:
            self._saved_at = now
        return due

    def _step(self, wrapped, model, optimizer, average, nonfinite, batch, state) -> dict:
        """One optimiser step on a batch of pairs (skipped where the gradient is not finite)."""
        prev, curr, teacher = batch
        losses = wrapped(
            prev.to(self.device), curr.to(self.device), None if teacher is None else teacher.to(self.device)
        )
        optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        norm = torch.nn.utils.clip_grad_norm_(model.parameters(), self.train_cfg.grad_clip)
        finite = bool(torch.isfinite(norm))
        loss = math.nan if finite else float(losses["total"].detach())
        if nonfinite.allows(finite, state["step"] + 1, loss):
            optimizer.step()
            if average:
                average.update(model.net)
        return losses

    def _report(self, losses: dict, state: dict, scheduler, pairs_per_s: float, logger, bar) -> None:
        logged = [k for k in (*LOSS_TERMS, *WEIGHT_TERMS) if k in losses]  # one copy to the host
        values = dict(zip(logged, torch.stack([losses[k].detach().float() for k in logged]).tolist()))
        if logger:
            logger.add(state, scheduler.get_last_lr()[0], values, pairs_per_s)
        bar.set_postfix({k: f"{v:.4g}" for k, v in values.items()}, refresh=False)  # this step's, then shown
        bar.update(1)
