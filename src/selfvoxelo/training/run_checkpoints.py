"""A training run's checkpoints: `checkpoints/last.pt` and `best.pt`, what a run resumes from, and
the checkpoint a fine-tune starts from.

Each write of last.pt keeps the one before as `previous.pt` (a hard link, so last.pt is whole at
every moment); a resume from an unreadable last.pt falls back on it with a warning.

A checkpoint holds the network, the loss weights, the optimiser, the scheduler, the training state
(step, epoch, position in the epoch, elapsed time), the random state and `runs`: each training run
behind the weights (data, sequences, steps), the last one this run.
"""

from __future__ import annotations

import os
import shutil
from datetime import date
from pathlib import Path

import torch

from ..config import Config
from ..errors import ConfigError, DataError, SelfVoxeLOError, log
from ..model.checkpoint import (
    code_version,
    config_differences,
    load_checkpoint,
    load_weights,
    save_checkpoint,
    stored_config,
    summarise,
)


def keep_previous(last: Path, previous: Path) -> None:
    """Make `previous` the checkpoint `last` is now, in one rename: a hard link where the file
    system has them, a copy elsewhere."""
    staged = previous.with_name(f".{previous.name}.tmp")
    staged.unlink(missing_ok=True)
    try:
        os.link(last, staged)
    except OSError:
        shutil.copyfile(last, staged)
    os.replace(staged, previous)


class RunCheckpoints:
    def __init__(self, out: Path, resume: bool, init_from: str | Path | None):
        self.out = out
        self.last = out / "checkpoints" / "last.pt"
        self.previous = out / "checkpoints" / "previous.pt"
        self.best = out / "checkpoints" / "best.pt"
        if self.last.exists() and not resume:
            raise ConfigError(
                f"{out}: already holds a training run; pass --resume to continue it or choose another --out"
            )
        if resume and not (self.last.exists() or self.previous.exists()):
            raise ConfigError(f"{self.last}: no checkpoint to resume from")
        if init_from and resume:
            raise ConfigError(f"--init-from {init_from}: a resumed run already has its weights; leave one out")
        self.resume_state = self._resumable() if resume else None
        self.init_from = Path(init_from) if init_from else None
        self.init_state = load_checkpoint(self.init_from) if init_from else None
        self.code_version = code_version()  # once: each save would ask git again

    def _resumable(self) -> dict:
        """last.pt, or previous.pt where last.pt cannot be read (a warning says so). Read to the host:
        an optimiser state mapped to CUDA would keep AdamW's step counts there, a sync per step."""
        try:
            return load_checkpoint(self.last)
        except DataError as fault:
            if not self.previous.exists():
                raise DataError(
                    self.last, f"{fault.fault}, and no previous.pt to fall back on: start afresh with --overwrite"
                ) from None
            try:
                state = load_checkpoint(self.previous)
            except DataError as second:
                raise DataError(
                    self.out / "checkpoints",
                    f"neither last.pt ({fault.fault}) nor previous.pt ({second.fault}) is readable: "
                    "start afresh with --overwrite",
                ) from None
            step = state["training"]["step"]
            log.warning("%s: %s; resuming from %s (step %s)", self.last, fault.fault, self.previous.name, step)
            return state

    def scheduled_steps(self, asked: int | None, default: int) -> int:
        """The schedule's length: a resumed run keeps its own, and refuses another."""
        if self.resume_state is None:
            return asked or default
        scheduled = self.resume_state["training"]["total_steps"]
        if asked and asked != scheduled:
            raise ConfigError(
                f"{self.out}: this run's one-cycle schedule spans {scheduled} steps; resume with "
                f"--max-steps {scheduled} (or leave it out), or start a new run"
            )
        return scheduled

    def earlier_runs(self) -> list[dict]:
        """The training runs behind the weights this run starts from."""
        if self.resume_state is not None:
            return self.resume_state.get("runs", [])[:-1]
        if self.init_state is not None:
            return self.init_state.get("runs", [])
        return []

    def save(self, path: Path, model, optimizer, scheduler, state: dict, run: dict, average=None) -> None:
        """Write a checkpoint atomically; a failed write is one line, and the previous one stays."""
        extra = {"average": average.state_dict()} if average else {}
        runs = [
            *self.earlier_runs(),
            {**run, "steps": state["step"], "code_version": self.code_version, "date": date.today().isoformat()},
        ]
        try:
            if path == self.last and self.last.exists():
                keep_previous(self.last, self.previous)
            save_checkpoint(
                path,
                model.net,
                self.code_version,
                loss=model.loss.state_dict(),
                optimizer=optimizer.state_dict(),
                scheduler=scheduler.state_dict(),
                training=state,
                runs=runs,
                rng={"torch": torch.get_rng_state()},
                **extra,
            )
        except OSError as error:
            raise SelfVoxeLOError(
                f"{path}: could not save the checkpoint ({error.strerror or error}); the previous one is intact"
            ) from None

    def start_from(self, model, config: Config) -> None:
        """Load `init_from`'s network and loss weights. Its architecture and voxel grid must be this
        config's; the voxel cap may differ (it decides how many voxels a sweep keeps, not what one
        means), so a fine-tune may keep more of a sweep than its start did."""
        state, path = self.init_state, self.init_from
        stored = stored_config(state, path)
        differing = [key for key in config_differences(stored, config) if key != "preprocess.max_voxels"]
        if differing:
            raise ConfigError(
                f"--init-from {path}: trained with config {stored.name!r}, which differs from config "
                f"{config.name!r} in {summarise(differing)}"
            )
        load_weights(model.net, state["model"], path)
        if "loss" in state:
            load_weights(model.loss, state["loss"], path)
        log.info("starting from %s (step %s of its run)", path, state.get("training", {}).get("step", "?"))

    def restore(self, model, optimizer, scheduler, config: Config) -> dict:
        """Continue the run in last.pt: the same config (a resumed run validates and reads as it
        began), weights, optimiser, scheduler and random state; returns its training state."""
        state = self.resume_state
        stored = stored_config(state, self.last)
        differing = config_differences(stored, config, ("preprocess", "model", "inference"))
        if differing:
            raise ConfigError(
                f"{self.last}: checkpoint was trained with config {stored.name!r}, which differs "
                f"from config {config.name!r} in {summarise(differing)}"
            )
        load_weights(model.net, state["model"], self.last)
        load_weights(model.loss, state["loss"], self.last)
        if len(state["optimizer"]["param_groups"]) != len(optimizer.param_groups):
            raise ConfigError(
                f"{self.last}: written by an older selfvoxelo whose optimiser had "
                f"{len(state['optimizer']['param_groups'])} parameter group(s); start a new run"
            )
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        torch.set_rng_state(state["rng"]["torch"])
        return state["training"]
