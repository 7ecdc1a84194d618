"""Checkpoints: the model's weights with the full config that built them and the code version.

A checkpoint is a dict {"config": plain dict, "code_version": str, "model": state dict} to which
training adds "optimizer", "scheduler", "step" and whatever else it needs, and "average" (the moving
average of the weights) when `train.ema_decay` is set. Writes are atomic.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import torch

from .. import __version__
from ..atomic import write_with
from ..config import Config, config_from_dict, load_config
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


def save_checkpoint(path: str | Path, model: SelfVoxeLONet, **extra) -> None:
    """Atomically write the model, its config and the code version (plus `extra` entries)."""
    state = {"config": model.config.to_dict(), "code_version": code_version(), "model": model.state_dict(), **extra}
    write_with(path, lambda tmp: torch.save(state, tmp))


def load_checkpoint(path: str | Path, device: torch.device | str = "cpu") -> dict:
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "no such checkpoint file")
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as error:  # torch raises many kinds for a corrupt or foreign file
        raise DataError(path, f"not a readable checkpoint ({type(error).__name__})") from None
    if not isinstance(state, dict) or "config" not in state or "model" not in state:
        raise DataError(path, "not a selfvoxelo checkpoint (no config or model entry)")
    return state


def load_model(
    path: str | Path, config: Config | str | Path | None = None, device: torch.device | str = "cpu"
) -> SelfVoxeLONet:
    """The model stored at `path`, built from its own config. Passing `config` checks that the
    checkpoint was made with it (same sizes), and refuses it in one line otherwise."""
    state = load_checkpoint(path, device)
    stored = config_from_dict(state["config"], f"{path} (stored config)")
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
    model.load_state_dict(inference_weights(state, stored))
    return model


def inference_weights(state: dict, config: Config) -> dict:
    """The state dict odometry reads: the moving average where the checkpoint has one and the config
    asks for it (`model.inference_weights`), the last step's weights otherwise."""
    if config.model.inference_weights == "average" and "average" in state:
        return state["average"]["weights"]
    return state["model"]


# Read at inference only: a checkpoint's weights serve any of their values.
INFERENCE_ONLY = {
    "model": {
        "motion_readout",
        "refine_passes",
        "encoder_dtype",
        "inference_weights",
        "own_yaw_bias_deg",
        "flow_fit_robust_m",
        "mirror_average",
        "reverse_average",
    },
    "preprocess": {"inference_max_voxels"},
}
SECTION_OF = {key: section for section, keys in INFERENCE_ONLY.items() for key in keys}


def set_inference(path: str | Path, **keys) -> None:
    """Rewrite (atomically) the inference-only keys a checkpoint's stored config names (the `model`
    keys `motion_readout`, `refine_passes`, `encoder_dtype`, `inference_weights`, `own_yaw_bias_deg`,
    `flow_fit_robust_m`, `mirror_average`, `reverse_average`, and `preprocess.inference_max_voxels`):
    its weights serve any of their values, so a model trained before the flow-fit readout can use it,
    a shipped one can take more passes, keep more of a sweep, encode in bfloat16 or read its last
    step's weights instead of their average, and training writes the own yaw it measured at its end."""
    unknown = set(keys) - set(SECTION_OF)
    if unknown:
        raise ConfigError(f"{path}: {', '.join(sorted(unknown))} is not read at inference only; retrain instead")
    state = load_checkpoint(path)
    stored = state["config"]["model"]
    # the own yaw is measured on the whole reading, so it belongs to its passes and its fit
    reading = {
        "refine_passes": stored.get("refine_passes", 1),
        "flow_fit_robust_m": stored.get("flow_fit_robust_m", 0.0),
    }
    changed = [key for key, value in reading.items() if keys.get(key, value) != value]
    if changed and stored.get("own_yaw_bias_deg") and "own_yaw_bias_deg" not in keys:
        raise ConfigError(
            f"{path}: its own yaw ({stored['own_yaw_bias_deg']:+g} deg) was measured with "
            f"{reading['refine_passes']} pass(es) and flow_fit_robust_m {reading['flow_fit_robust_m']:g}; "
            f"changing {', '.join(changed)}, name own_yaw_bias_deg too (0, then "
            "scripts/measure_own_yaw.py measures it for the new reading)"
        )
    config = dict(state["config"])
    for section in INFERENCE_ONLY:
        config[section] = dict(config.get(section, {}), **{k: v for k, v in keys.items() if SECTION_OF[k] == section})
    state["config"] = config_from_dict(config, f"{path} (stored config)").to_dict()  # validates the values
    write_with(path, lambda tmp: torch.save(state, tmp))


def config_differences(a: Config, b: Config, weights_only: bool = True) -> list[str]:
    """The preprocess and model keys in which a and b differ; with `weights_only`, leaving out those
    read at inference only (a checkpoint's weights serve either value)."""
    da, db = a.to_dict(), b.to_dict()
    return [
        f"{section}.{key}"
        for section in ("preprocess", "model")
        for key in da[section]
        if da[section][key] != db[section][key] and not (weights_only and key in INFERENCE_ONLY.get(section, ()))
    ]


def summarise(keys: list[str]) -> str:
    return ", ".join(keys[:4]) + (" ..." if len(keys) > 4 else "")
