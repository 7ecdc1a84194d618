"""`--device` as a torch device, refused in one line where this torch cannot run on it."""

from __future__ import annotations

import torch

from .errors import ConfigError


def torch_device(name: str | torch.device) -> torch.device:
    """cpu, cuda or cuda:N; an unknown name, or CUDA where torch has none, is a ConfigError (torch
    itself would fail later, deep inside loading a checkpoint or the first forward pass)."""
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise ConfigError(f"--device {name}: not a device (cpu, cuda or cuda:N)") from None
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"--device {name}: selfvoxelo runs on cpu or cuda")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"--device {name}: no CUDA device is available to torch here")
    if device.type == "cuda" and device.index is not None and device.index >= torch.cuda.device_count():
        raise ConfigError(f"--device {name}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    return device
