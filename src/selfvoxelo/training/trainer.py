"""The self-supervised training loop. It never reads a ground-truth pose: training sequences are
opened with `ground_truth=False`; only validation, on a held-out sequence, may score against one.

RUN/ holds `config.yaml`, `checkpoints/{last,best}.pt` (atomic: write, then rename), `log.csv` and
TensorBoard events under `tb/`. `resume=True` continues from last.pt with the model, optimiser,
scheduler, loss weights, data position and step (and the weights' moving average, with
`train.ema_decay`), so on the CPU the loss curve is the same as an uninterrupted run.
`init_from=CHECKPOINT` fine-tunes instead: a new run (step 0, its own schedule and optimiser)
that starts from another run's network and loss weights, e.g. the shipped model on your sweeps. Under
`torchrun` each rank trains on its own shard of pairs with DistributedDataParallel (NCCL on GPUs,
gloo on CPUs); rank 0 alone writes.
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from tqdm import tqdm

from .. import atomic
from ..config import Config, config_from_dict
from ..devices import torch_device
from ..errors import ConfigError, SelfVoxeLOError, log
from ..losses import SelfSupervisedLoss
from ..model.checkpoint import (
    config_differences,
    load_checkpoint,
    load_model,
    save_checkpoint,
    set_inference,
    summarise,
)
from ..model.network import SelfVoxeLONet, read_plainly
from . import budget
from .batches import CollatePairs, PreprocessedPairs, raise_worker_errors, worker_init
from .objective_module import SelfSupervisedModel
from .own_bias import own_yaw_deg
from .pairs import SweepPairs, open_training_sequences
from .sampler import ResumableSampler
from .validation import Validator
from .weight_average import WeightAverage

LOSS_TERMS = ("total", "sr", "eu", "ra", "tr", "fs")
# The learnt uncertainty weights s of u(l) = exp(-s) l + s: logged because their equilibrium,
# s = log l, is far off, and how far they got in a run sets how strongly each residual pulls.
WEIGHT_TERMS = ("s_alpha", "s_beta")
# Non-finite gradients in a row after which a run stops: one such step is skipped (an SVD's
# near-equal singular values can make one), this many means the run has diverged.
NONFINITE_LIMIT = 10


@dataclass
class TrainSummary:
    steps: int
    interrupted: bool
    elapsed_s: float
    best_score: float | None
    last: Path
    best: Path


class Distributed:
    """Rank, world size and the process group, from torchrun's environment (a single process otherwise)."""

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

    def barrier(self) -> None:
        if self.active:
            torch.distributed.barrier()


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
        self.minutes = minutes
        self.resume = resume
        self.progress = progress and self.dist.is_main
        self.last_path = self.out / "checkpoints" / "last.pt"
        self.best_path = self.out / "checkpoints" / "best.pt"
        if self.last_path.exists() and not resume:
            raise ConfigError(
                f"{self.out}: already holds a training run; pass --resume to continue it or choose another --out"
            )
        if resume and not self.last_path.exists():
            raise ConfigError(f"{self.last_path}: no checkpoint to resume from")
        if init_from and resume:
            raise ConfigError(f"--init-from {init_from}: a resumed run already has its weights; leave one out")
        # Read to the host: every entry is copied into the device's tensors, and an optimiser state
        # mapped to CUDA would keep AdamW's step counts there, a host sync per parameter every step.
        self.resume_state = load_checkpoint(self.last_path) if resume else None
        self.init_from = Path(init_from) if init_from else None
        self.init_state = load_checkpoint(self.init_from) if init_from else None
        self.max_steps = max_steps or self.train_cfg.max_steps
        if self.resume_state is not None:
            scheduled = self.resume_state["training"]["total_steps"]
            if max_steps and max_steps != scheduled:
                raise ConfigError(
                    f"{self.out}: this run's one-cycle schedule spans {scheduled} steps; resume with "
                    f"--max-steps {scheduled} (or leave it out), or start a new run"
                )
            self.max_steps = scheduled
        self.pairs = SweepPairs(open_training_sequences(data, sequences), tuple(self.train_cfg.gaps))
        if len(self.pairs) < self.train_cfg.batch_size * self.dist.world_size:
            raise ConfigError(
                f"{data}: {len(self.pairs)} training pairs, fewer than one batch "
                f"({self.train_cfg.batch_size} pairs x {self.dist.world_size} rank(s))"
            )
        # --minutes without --max-steps: the schedule's length follows the measured rate (budget.py)
        self.fit_to_budget = bool(minutes and not max_steps)
        self.validator = Validator(data, validation, config, self.device) if validation else None
        self.validating_s, self.last_validation_s = 0.0, None  # this process's time in validation
        if self.validator and self.validator.name in [seq.name for seq in self.pairs.sequences]:
            raise ConfigError(
                f"--val-sequence {validation}: sequence {self.validator.name} is also trained on; "
                f"validation needs a held-out sequence"
            )

    # ---- building ----------------------------------------------------------------------------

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
        return model, wrapped, optimizer, self._scheduler(optimizer, self.max_steps)

    def _scheduler(self, optimizer, total_steps: int, at_step: int = 0, pct_start: float | None = None):
        cfg = self.train_cfg
        return budget.one_cycle(
            optimizer,
            [cfg.lr, cfg.uncertainty_lr],
            total_steps,
            cfg.pct_start if pct_start is None else pct_start,
            at_step,
        )

    def _replan(
        self, state: dict, timed_from: tuple[int, float, float], budget_s: float, validation_s: float = 0.0
    ) -> int:
        """The run's new length from its own rate, validations left out of it (all ranks agree on the
        shortest). A validation of `validation_s` is planned every validate_every steps and at the end."""
        validated = self.validating_s - timed_from[2]
        per_step = (state["elapsed_s"] - timed_from[1] - validated) / (state["step"] - timed_from[0])
        cap, every = self.train_cfg.max_steps, self.train_cfg.validate_every
        fit = budget.steps_that_fit(
            state["step"], state["elapsed_s"], per_step, budget_s, math.inf, validation_s, every
        )
        steps = torch.tensor([min(fit, cap)], device=self.device)
        if self.dist.active:
            torch.distributed.all_reduce(steps, op=torch.distributed.ReduceOp.MIN)
        log.info(
            "step %d: %.2f s a step%s, planning %d steps for %.1f min",
            state["step"],
            per_step,
            f" and {validation_s:.1f} s a validation" if validation_s else "",
            int(steps),
            budget_s / 60,
        )
        if fit > cap:  # say so, or a user reads the plan as filling the budget
            log.warning(
                "the budget would hold %d steps, but train.max_steps caps the run at %d (about %.0f min): "
                "raise it in the config to use the whole budget",
                fit,
                cap,
                (state["elapsed_s"] + (cap - state["step"]) * (per_step + validation_s / (every or 1))) / 60,
            )
        return int(steps)

    def _replanned(self, state: dict, timed_from: tuple[int, float, float], budget_s: float, optimizer, scheduler):
        """The schedule re-planned to the budget at this step. Within the warm-up (the early plan) it
        starts afresh on the new length; from the end of the warm-up on, the rate stays where it is
        and the rest of the anneal takes the new length, with room left for the validations to come."""
        step, total, peak = state["step"], self.max_steps, budget.warmup_end(scheduler)
        if step < math.floor(peak):
            self.max_steps = state["total_steps"] = self._replan(state, timed_from, budget_s)
            return self._scheduler(optimizer, self.max_steps, step)
        share = max(budget.anneal_share(step, total, peak), 0.0)
        planned = self._replan(state, timed_from, budget_s, self.last_validation_s or 0.0)
        longest = budget.longest_keeping_rate(step, share)
        if planned > longest:
            log.info(
                "step %d: the anneal, %.0f %% done, stretches to %d steps at most without a jump in the rate",
                step,
                100 * share,
                longest,
            )
        self.max_steps = state["total_steps"] = min(planned, longest)
        return self._scheduler(optimizer, self.max_steps, step, budget.pct_keeping_rate(step, share, self.max_steps))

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
        if self.resume_state is not None and "average" in self.resume_state:
            average.load_state_dict(self.resume_state["average"])
        return average

    # ---- checkpoints ---------------------------------------------------------------------------

    def _save(self, path: Path, model, optimizer, scheduler, state: dict) -> None:
        extra = {"average": self.average.state_dict()} if self.average else {}
        try:
            save_checkpoint(
                path,
                model.net,
                loss=model.loss.state_dict(),
                optimizer=optimizer.state_dict(),
                scheduler=scheduler.state_dict(),
                training=state,
                rng={"torch": torch.get_rng_state()},
                **extra,
            )
        except OSError as error:
            raise SelfVoxeLOError(
                f"{path}: could not save the checkpoint ({error.strerror or error}); the previous one is intact"
            ) from None

    def _start_from(self, model) -> None:
        """Load `init_from`'s network and loss weights. Its architecture and voxel grid must be this
        config's; the voxel cap may differ (it decides how many voxels a sweep keeps, not what
        one means), so a fine-tune may keep more of a sweep than its start did."""
        state, path = self.init_state, self.init_from
        stored = config_from_dict(state["config"], f"{path} (stored config)")
        differing = [key for key in config_differences(stored, self.config) if key != "preprocess.max_voxels"]
        if differing:
            raise ConfigError(
                f"--init-from {path}: trained with config {stored.name!r}, which differs from config "
                f"{self.config.name!r} in {summarise(differing)}"
            )
        model.net.load_state_dict(state["model"])
        if "loss" in state:
            model.loss.load_state_dict(state["loss"])
        log.info("starting from %s (step %s of its run)", path, state.get("training", {}).get("step", "?"))

    def _restore(self, model, optimizer, scheduler) -> dict:
        state = self.resume_state
        stored = config_from_dict(state["config"], f"{self.last_path} (stored config)")
        # a resumed run keeps validating as it began, so the readout must match too
        # (the own yaw is measured at the end of a run, not configured)
        differing = [
            key
            for key in config_differences(stored, self.config, weights_only=False)
            if key != "model.own_yaw_bias_deg"
        ]
        if differing:
            raise ConfigError(
                f"{self.last_path}: checkpoint was trained with config {stored.name!r}, which differs "
                f"from config {self.config.name!r} in {summarise(differing)}"
            )
        model.net.load_state_dict(state["model"])
        model.loss.load_state_dict(state["loss"])
        if len(state["optimizer"]["param_groups"]) != len(optimizer.param_groups):
            raise ConfigError(
                f"{self.last_path}: written by an older selfvoxelo whose optimiser had "
                f"{len(state['optimizer']['param_groups'])} parameter group(s); start a new run"
            )
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        torch.set_rng_state(state["rng"]["torch"])
        return state["training"]

    # ---- the loop ------------------------------------------------------------------------------

    def run(self) -> TrainSummary:
        model, wrapped, optimizer, scheduler = self._build()
        self.model = model
        state = {
            "step": 0,
            "epoch": 0,
            "position": 0,
            "elapsed_s": 0.0,
            "best_score": None,
            "total_steps": self.max_steps,
        }
        if self.resume:
            state = self._restore(model, optimizer, scheduler)
            if state["step"] >= self.max_steps:
                log.info("training already reached %d steps", state["step"])
        elif self.init_state is not None:
            self._start_from(model)
        self.average = self._weight_average(model.net)
        if self.dist.is_main:
            self.out.mkdir(parents=True, exist_ok=True)
            atomic.write_text(self.out / "config.yaml", self.config.to_yaml())
        logger = TrainingLog(self.out, resume_step=state["step"]) if self.dist.is_main else None
        sampler = ResumableSampler(len(self.pairs), self.train_cfg.seed, self.dist.rank, self.dist.world_size)
        batches_per_epoch = sampler.per_rank() // self.train_cfg.batch_size
        budget_s = self.minutes * 60.0 if self.minutes else math.inf
        stop = StopRequest()
        bar = tqdm(
            total=self.max_steps, initial=state["step"], unit="step", disable=not self.progress, dynamic_ncols=True
        )
        start = time.perf_counter() - state["elapsed_s"]
        first_step = state["step"]  # a resumed run times its own steps
        timed_from, plans_done, nonfinite = None, 0, 0
        replan_at = (
            budget.next_plan(first_step, first_step, self.max_steps, budget.warmup_end(scheduler), 0)
            if self.fit_to_budget
            else None
        )
        if replan_at and self.validator and self.train_cfg.validate_every:
            self._validate(state, model, optimizer, scheduler, why="start")  # timed for the plan
        model.train()
        try:
            while state["step"] < self.max_steps:
                sampler.set_position(state["epoch"], state["position"] * self.train_cfg.batch_size)
                tick = time.perf_counter()
                for prev, curr in raise_worker_errors(self._loader(sampler)):
                    losses = wrapped(prev.to(self.device), curr.to(self.device))
                    optimizer.zero_grad(set_to_none=True)
                    losses["total"].backward()
                    norm = torch.nn.utils.clip_grad_norm_(model.parameters(), self.train_cfg.grad_clip)
                    # One NaN update would make every weight and every later checkpoint NaN. The norm
                    # is the same on every rank (DDP averaged the gradients), so all skip together.
                    if torch.isfinite(norm):
                        optimizer.step()
                        if self.average:
                            self.average.update(model.net)
                        nonfinite = 0
                    else:
                        nonfinite += 1
                        log.warning(
                            "step %d: the gradient is not finite (loss %s); the update is skipped",
                            state["step"] + 1,
                            f"{float(losses['total'].detach()):.4g}",
                        )
                        if nonfinite >= NONFINITE_LIMIT:
                            raise SelfVoxeLOError(
                                f"training diverged at step {state['step'] + 1}: {nonfinite} steps in a row had "
                                f"non-finite gradients; {self.last_path} holds the last checkpoint written "
                                f"before them, if any (lower train.lr, or check the data)"
                            )
                    scheduler.step()
                    state["step"] += 1
                    state["position"] += 1
                    now = time.perf_counter()
                    state["elapsed_s"] = now - start
                    if replan_at and state["step"] == first_step + budget.TIMED_FROM:
                        timed_from = (state["step"], state["elapsed_s"], self.validating_s)
                    if replan_at == state["step"]:
                        plans_done = 1 if state["step"] == first_step + budget.FIRST_PLAN else 2
                        scheduler = self._replanned(state, timed_from, budget_s, optimizer, scheduler)
                        timed_from = (state["step"], state["elapsed_s"], self.validating_s)  # the next plan's rate
                        replan_at = budget.next_plan(
                            state["step"], first_step, self.max_steps, budget.warmup_end(scheduler), plans_done
                        )
                        bar.total = self.max_steps
                    pairs_per_s = self.train_cfg.batch_size * self.dist.world_size / max(now - tick, 1e-9)
                    tick = now
                    logged = [k for k in (*LOSS_TERMS, *WEIGHT_TERMS) if k in losses]  # one copy to the host
                    values = dict(zip(logged, torch.stack([losses[k].detach().float() for k in logged]).tolist()))
                    if logger:
                        logger.add(state, scheduler.get_last_lr()[0], values, pairs_per_s)
                    bar.update(1)
                    bar.set_postfix({k: f"{v:.4g}" for k, v in values.items()}, refresh=False)
                    self._maybe_checkpoint(state, model, optimizer, scheduler, batches_per_epoch)
                    out_of_time = state["elapsed_s"] >= budget_s
                    if self.dist.any(out_of_time or stop.requested, self.device) or state["step"] >= self.max_steps:
                        break
                else:
                    state["epoch"] += 1
                    state["position"] = 0
                    self._validate(state, model, optimizer, scheduler, why=f"epoch {state['epoch']}")
                    continue
                if state["position"] >= batches_per_epoch:
                    state["epoch"] += 1
                    state["position"] = 0
                if stop.requested:
                    break
                if state["elapsed_s"] >= budget_s:
                    log.info("time budget of %.1f min reached at step %d", self.minutes, state["step"])
                    break
        finally:
            bar.close()
            stop.restore()
            if logger:  # also when the run fails: what was logged stays readable, TensorBoard's events included
                logger.close()
        interrupted = stop.requested
        if interrupted:
            log.warning("interrupted at step %d; saving %s (continue with --resume)", state["step"], self.last_path)
        if self.dist.is_main:
            self._save(self.last_path, model, optimizer, scheduler, state)
        if not interrupted:
            self._validate(state, model, optimizer, scheduler, why="end of training")
            if self.dist.is_main and self.train_cfg.own_bias_pairs:
                self._measure_own_yaw()
        self.dist.barrier()
        return TrainSummary(
            state["step"], interrupted, state["elapsed_s"], state["best_score"], self.last_path, self.best_path
        )

    def _measure_own_yaw(self) -> None:
        """Write into last.pt and best.pt the yaw each one's net reads whatever the scene (own_bias.py)."""
        measured = {}  # training step -> own yaw: best.pt is often last.pt's weights
        for path in (self.last_path, self.best_path):
            step = load_checkpoint(path)["training"]["step"]
            if step not in measured:
                net = read_plainly(load_model(path, device=self.device).eval())
                measured[step], error = own_yaw_deg(net, self.pairs, self.train_cfg.own_bias_pairs, self.progress)
                log.info(
                    "%s (step %d): the net's own yaw is %+.4f deg a frame (+-%.4f), taken off at inference",
                    path.name,
                    step,
                    measured[step],
                    error,
                )
            set_inference(path, own_yaw_bias_deg=round(measured[step], 5))

    def _maybe_checkpoint(self, state, model, optimizer, scheduler, batches_per_epoch) -> None:
        cfg = self.train_cfg
        if self.dist.is_main and state["step"] % cfg.checkpoint_every == 0:
            self._save(self.last_path, model, optimizer, scheduler, state)
        if cfg.validate_every and state["step"] % cfg.validate_every == 0:
            self._validate(state, model, optimizer, scheduler, why=f"step {state['step']}")

    def _validate(self, state, model, optimizer, scheduler, why: str) -> None:
        """Score on the held-out sequence (rank 0) and keep best.pt; without one, best.pt follows last.
        Timed on every rank (the others wait at the barrier), for the budget's plan."""
        began = time.perf_counter()
        self._score_and_keep_best(state, model, optimizer, scheduler, why)
        self.last_validation_s = time.perf_counter() - began
        self.validating_s += self.last_validation_s

    def _score_and_keep_best(self, state, model, optimizer, scheduler, why: str) -> None:
        if not self.dist.is_main:
            self.dist.barrier()
            return
        if self.validator is None:
            self._save(self.best_path, model, optimizer, scheduler, state)
        else:
            model.eval()
            with self.average.swapped_into(model.net) if self.average else contextlib.nullcontext():
                score, summary = self.validator.score(model)
            model.train()
            log.info("validation (%s) on %s: %s", why, self.validator.name, summary)
            if state["best_score"] is None or score < state["best_score"]:
                state["best_score"] = score
                self._save(self.best_path, model, optimizer, scheduler, state)
        self.dist.barrier()


class StopRequest:
    """Ctrl-C (SIGINT) and kill (SIGTERM) ask the loop to stop after the step in progress, so the
    checkpoint it then saves is consistent (optimiser, scheduler and step counter agree)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.requested = False
        self._previous = {}
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}

    def _handle(self, signum, frame):
        if self.requested:  # a second Ctrl-C: stop now
            raise KeyboardInterrupt
        self.requested = True

    def restore(self) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)


class TrainingLog:
    """log.csv (one row per step) and TensorBoard scalars; a resumed run drops rows past its step."""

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
        from torch.utils.tensorboard import SummaryWriter

        self.tensorboard = SummaryWriter(str(out / "tb"), purge_step=resume_step + 1 if resume_step else None)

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
        for k, v in values.items():
            self.tensorboard.add_scalar(f"{'uncertainty' if k in WEIGHT_TERMS else 'loss'}/{k}", v, state["step"])
        self.tensorboard.add_scalar("train/lr", lr, state["step"])
        self.tensorboard.add_scalar("train/pairs_per_s", pairs_per_s, state["step"])

    def close(self) -> None:
        self.file.close()
        self.tensorboard.close()
