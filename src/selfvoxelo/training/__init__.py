"""Self-supervised training: pairs of sweeps (never their poses), augmentation, the loop with
checkpoints, resume, validation, logging and DistributedDataParallel."""

from .trainer import Trainer, TrainSummary

__all__ = ["Trainer", "TrainSummary"]
