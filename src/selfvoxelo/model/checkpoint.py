"""Checkpoints: the model's weights with the full config that built them and the code version.

A checkpoint is a dict {"config": plain dict, "code_version": str, "model": state dict} to which
training adds "optimizer", "scheduler", "step", "runs" (the training runs behind the weights: data,
sequences, steps) and "average" (the moving average of the weights) when `train.ema_decay` is set.
The config's `inference` section says how odometry reads the weights; `set_inference` changes it
and nothing else. A checkpoint written by an older selfvoxelo is migrated on load (`config.migrate`).
Writes are atomic.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import torch

from .. import __version__
from ..atomic import write_with
from ..config import Config, InferenceConfig, config_from_dict, load_config, migrate
from ..errors import ConfigError, DataError
from .network import SelfVoxeLONet


def code_version() -> str:
    """selfvoxelo's version, plus the git commit of the source tree when it is a checkout."""
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=Path(__file__).parent,
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return f"{__version__}+{commit}" if commit else __version__


def build_model(config: Config | str | Path, device: torch.device | str = "cpu") -> SelfVoxeLONet:
    if not isinstance(config, Config):
        config = load_config(config)
    return SelfVoxeLONet(config).to(device)


def save_checkpoint(path: str | Path, model: SelfVoxeLONet, version: str | None = None, **extra) -> None:
    """Atomically write the model, its config and the code version (`version`, else read from git
    now), plus `extra` entries."""
    version = version or code_version()
    state = {"config": model.config.to_dict(), "code_version": version, "model": model.state_dict(), **extra}
    write_with(path, lambda tmp: torch.save(state, tmp))


def load_checkpoint(path: str | Path, device: torch.device | str = "cpu") -> dict:
    """The checkpoint's entries, its stored config in today's layout (or one line naming the fault)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "no such checkpoint file")
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as error:  # torch raises many kinds for a corrupt or foreign file
        raise DataError(path, f"not a readable checkpoint ({type(error).__name__})") from None
    if not isinstance(state, dict) or "config" not in state or "model" not in state:
        raise DataError(path, "not a selfvoxelo checkpoint (no config or model entry)")
    state["config"] = migrate(state["config"], f"{path} (stored config)")
    return state


def stored_config(state: dict, path: str | Path) -> Config:
    return config_from_dict(state["config"], f"{path} (stored config)")


def load_model(
    path: str | Path, config: Config | str | Path | None = None, device: torch.device | str = "cpu"
) -> SelfVoxeLONet:
    """The model stored at `path`, built from its own config. Passing `config` checks that the
    checkpoint was made with it (same grid and architecture), and refuses it in one line otherwise;
    the model then reads as `config`'s inference section says."""
    state = load_checkpoint(path, device)
    stored = stored_config(state, path)
    if config is not None:
        wanted = config if isinstance(config, Config) else load_config(config)
        differing = config_differences(stored, wanted)
        if differing:
            raise ConfigError(
                f"{path}: checkpoint was trained with config {stored.name!r}, which differs "
                f"from config {wanted.name!r} in {summarise(differing)}"
            )
        stored = wanted
    model = SelfVoxeLONet(stored).to(device)
    load_weights(model, inference_weights(state, stored), path)
    return model


def load_weights(module: torch.nn.Module, weights: dict, path: str | Path) -> None:
    """`weights` into `module`, or one line: weights that do not fit the config stored beside them
    mean a file altered or written by another program, which no setting can mend."""
    try:
        module.load_state_dict(weights)
    except (RuntimeError, KeyError, TypeError) as error:
        lines = [line.strip() for line in str(error).splitlines() if line.strip()]
        detail = lines[1] if len(lines) > 1 else (lines[0] if lines else type(error).__name__)
        raise DataError(
            path, f"its weights do not fit its stored config ({detail[:160]}); use another checkpoint or retrain"
        ) from None


def inference_weights(state: dict, config: Config) -> dict:
    """The state dict odometry reads: the moving average where the checkpoint has one and the config
    asks for it (`inference.weights`), the last step's weights otherwise."""
    if config.inference.weights == "average" and "average" in state:
        return state["average"]["weights"]
    return state["model"]


def set_inference(path: str | Path, **keys) -> Config:
    """Rewrite (atomically) a checkpoint's inference settings; return its new config. Its weights
    serve any inference values; every other key is fixed by the weights, and naming one is a
    one-line error."""
    known = set(InferenceConfig.model_fields)
    unknown = sorted(set(keys) - known)
    if unknown:
        raise ConfigError(
            f"{path}: {', '.join(unknown)} is not an inference setting (those are {', '.join(sorted(known))}); "
            "the architecture and training keys are fixed by the weights: retrain instead"
        )
    state = load_checkpoint(path)
    config = dict(state["config"])
    config["inference"] = {**config.get("inference", {}), **keys}
    new = config_from_dict(config, f"{path} (inference settings)")
    state["config"] = new.to_dict()
    write_with(path, lambda tmp: torch.save(state, tmp))
    return new


def config_differences(a: Config, b: Config, sections: tuple[str, ...] = ("preprocess", "model")) -> list[str]:
    """The keys of `sections` in which a and b differ (by default those that fix the weights)."""
    da, db = a.to_dict(), b.to_dict()
    return [f"{section}.{key}" for section in sections for key in da[section] if da[section][key] != db[section][key]]


def summarise(keys: list[str]) -> str:
    return ", ".join(keys[:4]) + (" ..." if len(keys) > 4 else "")
