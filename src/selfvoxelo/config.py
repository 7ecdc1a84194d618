"""Typed configuration: pydantic models with unknown keys refused, loaded from built-in names or YAML.

`Config` has one section per part of the system: `preprocess`, `model` (the architecture),
`loss`, `train`, and `inference` (how odometry reads a trained network; its weights serve any
inference values). The code's defaults are the paper's sizes; `configs/paper.yaml` spells them out,
`configs/small.yaml` is the light model for 2-core CPU training, and `configs/small_sim_highways.yaml`
is the recipe of the shipped model. docs/configuration.md lists every key (`selfvoxelo.config_docs`).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .errors import ConfigError

BUILTIN_CONFIGS = ("paper", "small", "small_sim_highways")

Vec3 = tuple[float, float, float]
Metres = Annotated[float, Field(ge=0.0)]


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class PreprocessConfig(Section):
    """Range image, normals and voxel grid (paper Sec. 3.1)."""

    range_rows: int = Field(64, ge=1, description="rows of the range image the normals are computed on")
    range_cols: int = Field(1024, ge=1, description="columns of the range image")
    fov_up_deg: float = Field(3.0, description="upper edge of the range image's vertical field of view")
    fov_down_deg: float = Field(-25.0, description="lower edge of the range image's vertical field of view")
    normal_reach: int = Field(2, ge=1, description="pixels looked past an empty neighbour pixel for a normal")
    normal_max_gap_m: float = Field(
        1.0, gt=0.0, description="a neighbour farther than max(gap_m, gap_rel * range) is across an edge"
    )
    normal_max_gap_rel: float = Field(0.1, gt=0.0, description="relative part of that edge test")
    voxel_size: Vec3 = Field((0.1, 0.1, 0.2), description="voxel edge lengths (m) along x, y, z")
    extent_min: Vec3 = Field((-70.4, -38.4, -3.0), description="grid's lower corner (m), LiDAR frame")
    extent_max: Vec3 = Field((70.4, 38.4, 5.0), description="grid's upper corner (m), LiDAR frame")
    max_voxels: int = Field(
        40000,
        ge=1,
        description="voxels a sweep keeps in training (the nearest to the sensor); see inference.max_voxels",
    )

    @model_validator(mode="after")
    def _grid_fits(self):
        for lo, hi, size, axis in zip(self.extent_min, self.extent_max, self.voxel_size, "xyz"):
            cells = (hi - lo) / size
            if size <= 0 or hi <= lo or abs(cells - round(cells)) > 1e-6:
                raise ValueError(
                    f"extent along {axis} ({lo}..{hi} m) must be a positive whole number of {size} m voxels"
                )
        if self.fov_up_deg <= self.fov_down_deg:
            raise ValueError("fov_up_deg must be above fov_down_deg")
        return self

    @property
    def grid_shape(self) -> tuple[int, int, int]:
        """Cells along (z, y, x)."""
        cells = [round((hi - lo) / s) for lo, hi, s in zip(self.extent_min, self.extent_max, self.voxel_size)]
        return (cells[2], cells[1], cells[0])


class ModelConfig(Section):
    """The network's architecture (paper Sec. 3.1-3.3): what the weights are."""

    sparse_backend: Literal["torch", "spconv"] = Field(
        "torch", description="sparse convolution: the pure-PyTorch one, or spconv (CUDA only)"
    )
    input_scale_m: float = Field(10.0, gt=0.0, description="voxel coordinates enter the net divided by this")
    voxel_offsets: bool = Field(
        False, description="also feed each mean point's offset from its cell centre (not in the paper)"
    )
    encoder_channels: tuple[int, int, int, int] = Field(
        (16, 32, 64, 64), description="channels of the encoder's four levels (the last three stride 2)"
    )
    encoder_blocks: int = Field(2, ge=1, description="submanifold convs per level after its entry conv")
    bev_channels: int = Field(64, ge=1, description="channels of a sweep's bird's-eye-view map")
    bev_coordinates: bool = Field(
        False, description="add each BEV cell's x, y as two channels before the trunk (not in the paper)"
    )
    trunk_channels: tuple[int, ...] = Field((64, 128, 256), description="one stride-2 ResNet stage each")
    trunk_blocks: int = Field(1, ge=1, description="residual blocks per trunk stage")
    flow_stages: tuple[int, ...] = Field((0, 1), description="trunk stages with a scene-flow head")
    flow_head_channels: int = Field(32, ge=1, description="hidden channels of a flow head")
    fc_channels: int = Field(256, ge=1, description="hidden units of the regression head")

    @model_validator(mode="after")
    def _flow_stages_exist(self):
        if len(self.flow_stages) < 1 or any(not 0 <= s < len(self.trunk_channels) for s in self.flow_stages):
            raise ValueError(f"flow_stages {self.flow_stages} must name stages 0..{len(self.trunk_channels) - 1}")
        return self


class LossConfig(Section):
    """The self-supervised objective (paper Sec. 3.2-3.3, Eq. 2-10) and the ablation switches of Table 3."""

    motion: Literal["regression", "flow_fit"] = Field(
        "regression",
        description="the motion the losses score: the regression head's (the paper's), or the rigid fit to "
        "the flow heads, which trains the flows through the fit",
    )
    spherical: bool = Field(True, description="L_sr on (off: no reprojection term)")
    euclidean: bool = Field(False, description="L_eu instead of L_sr (ablation)")
    range_alignment: bool = Field(True, description="L_ra on; it trains the confidences only, as in the paper")
    transformation_residual: bool = Field(True, description="L_tr on")
    flow_supervision: bool = Field(True, description="L_fs on")
    confidence: bool = Field(True, description="weight matches by predicted confidences (off: all 1)")
    w_sr: float = Field(1.0, ge=0.0, description="weight of L_sr (or L_eu)")
    w_ra: float = Field(1.0, ge=0.0, description="weight of L_ra")
    w_tr: float = Field(1.0, ge=0.0, description="weight of L_tr")
    w_fs: float = Field(
        0.1, ge=0.0, description="weight of L_fs; it shares u_alpha with L_tr, so 1 would let young flows mute L_tr"
    )
    gamma: float = Field(0.05, ge=0.0, description="weight of -log M in L_ra")
    epsilon: float = Field(0.1, ge=0.0, description="added to normalised ICP weights (paper Eq. 8)")
    icp_iterations: int = Field(6, ge=1, description="Gauss-Newton steps of L_tr's ICP ('a few')")
    icp_max_distance: float = Field(1.5, gt=0.0, description="metres; farther ICP matches are left out")
    flow_head_weights: tuple[float, ...] = Field((1.0, 0.5), description="L_fs weight of each flow head")


class TrainConfig(Section):
    """The training loop (AdamW with a one-cycle schedule) and its augmentations."""

    seed: int = Field(0, description="seed of the weights, the pair order and the augmentations")
    batch_size: int = Field(2, ge=1, description="pairs per optimiser step (per rank)")
    max_steps: int = Field(
        3000, ge=1, description="length of the one-cycle schedule; with --minutes, the most steps the budget may plan"
    )
    lr: float = Field(1e-3, gt=0.0, description="peak learning rate of the network")
    uncertainty_lr: float = Field(
        1e-3, gt=0.0, description="learning rate of the uncertainty weights s; much faster can collapse the net"
    )
    weight_decay: float = Field(1e-4, ge=0.0, description="AdamW weight decay of the network")
    pct_start: float = Field(0.1, gt=0.0, lt=1.0, description="share of the schedule spent warming up")
    grad_clip: float = Field(10.0, gt=0.0, description="gradient norm clip")
    gaps: tuple[int, ...] = Field((1, 2), description="pairs (t - gap, t): consecutive and skip-one")
    max_yaw_deg: float = Field(5.0, ge=0.0, description="random rotation of both sweeps of a pair about z")
    relative_shift_m: tuple[Metres, Metres] = Field(
        (0.0, 0.0),
        description="random shift of the current sweep alone, +- these metres in x and y (not in the paper): "
        "sideways motion, which a car never makes",
    )
    mirror_pairs: float = Field(0.0, ge=0.0, le=1.0, description="share of pairs mirrored y -> -y (not in the paper)")
    point_dropout: float = Field(0.1, ge=0.0, lt=1.0, description="share of points dropped per sweep")
    reverse_pairs: float = Field(
        0.5, ge=0.0, le=1.0, description="share of pairs fed as (t, t - gap), so a net cannot learn a street's speed"
    )
    ema_decay: float = Field(
        0.0, ge=0.0, lt=1.0, description="decay of a moving average of the weights kept in checkpoints (0: none)"
    )
    workers: int = Field(1, ge=0, description="DataLoader workers doing the CPU preprocessing")
    checkpoint_every: int = Field(100, ge=1, description="steps between last.pt writes")
    checkpoint_minutes: float = Field(
        3.0, ge=0.0, description="minutes between last.pt writes as well, so a crash loses at most these (0: off)"
    )
    validate_every: int = Field(500, ge=0, description="steps between validations (also at each epoch end)")
    validation_frames: int = Field(300, ge=2, description="frames of the held-out sequence scored")
    validation_score: Literal["auto", "t_rel", "icp_drift", "loss"] = Field(
        "auto",
        description="how validation ranks checkpoints: t_rel (needs poses), icp_drift or loss (no ground "
        "truth read); auto: t_rel where the sequence has poses, else icp_drift",
    )
    validation_pairs: int = Field(48, ge=1, description="pairs scored by icp_drift and loss")


class InferenceConfig(Section):
    """How odometry reads a trained network. Not part of the architecture: a checkpoint's weights
    serve any of these values, so `selfvoxelo checkpoint set` may change them."""

    motion_readout: Literal["regression", "flow_fit", "flow_fit_planar"] = Field(
        "regression",
        description="the motion read: the regression head's (the paper's), or a rigid fit to the flow heads, "
        "6-DoF or planar (a yaw and a translation)",
    )
    flow_fit_robust_m: float = Field(
        0.0, ge=0.0, description="refit the flow fit with a Cauchy loss of this scale (m) per cell; 0: least squares"
    )
    refine_passes: int = Field(
        1, ge=1, le=10, description="passes over each pair; each later pass reads what the motion so far left"
    )
    mirror_average: bool = Field(
        False, description="also read each pair mirrored (y -> -y) and average: what does not mirror cancels"
    )
    reverse_average: bool = Field(
        False, description="also read each pair backwards and average the inverse in: a bias of the net cancels"
    )
    max_voxels: int | None = Field(
        None, ge=1, description="voxels a sweep keeps at inference (the nearest); None: preprocess.max_voxels"
    )
    encoder_dtype: Literal["float32", "bfloat16"] = Field(
        "float32", description="dtype of the encoder's levels 1-3; bfloat16 is fast on CPUs with AMX and on GPUs"
    )
    weights: Literal["average", "last"] = Field(
        "average", description="a checkpoint's moving average of the weights where it has one, or its last weights"
    )


class Config(Section):
    name: str = Field("custom", description="the config's name, stored in checkpoints")
    preprocess: PreprocessConfig = PreprocessConfig()
    model: ModelConfig = ModelConfig()
    loss: LossConfig = LossConfig()
    train: TrainConfig = TrainConfig()
    inference: InferenceConfig = InferenceConfig()

    @model_validator(mode="after")
    def _sections_agree(self):
        loss = self.loss
        if loss.motion == "flow_fit" and self.inference.motion_readout == "regression":
            raise ValueError(
                "loss.motion flow_fit trains the flow heads, not the regression head: "
                "inference.motion_readout must be flow_fit (or flow_fit_planar) too"
            )
        terms = (loss.spherical, loss.euclidean, loss.range_alignment, loss.transformation_residual)
        if not (any(terms) or loss.flow_supervision):
            raise ValueError(
                "every loss term is off (loss.spherical, euclidean, range_alignment, "
                "transformation_residual, flow_supervision): nothing would train"
            )
        y_low, y_high = self.preprocess.extent_min[1], self.preprocess.extent_max[1]
        if self.inference.mirror_average and abs(y_low + y_high) > 1e-9:
            raise ValueError(
                f"inference.mirror_average mirrors the voxels about y = 0, but the grid's y extent "
                f"({y_low:g}..{y_high:g} m) is not symmetric about it"
            )
        if loss.flow_supervision and len(loss.flow_head_weights) < len(self.model.flow_stages):
            raise ValueError(
                f"loss.flow_head_weights has {len(loss.flow_head_weights)} weight(s) for "
                f"{len(self.model.flow_stages)} flow heads (model.flow_stages)"
            )
        return self

    def inference_preprocess(self) -> PreprocessConfig:
        """The preprocessing odometry reads sweeps with: the training grid, capped at inference.max_voxels."""
        if self.inference.max_voxels is None:
            return self.preprocess
        return self.preprocess.model_copy(update={"max_voxels": self.inference.max_voxels})

    def with_inference(self, **changes) -> Config:
        """This config with some inference keys changed (validated)."""
        inference = InferenceConfig.model_validate({**self.inference.model_dump(), **changes})
        return Config.model_validate({**self.model_dump(), "inference": inference.model_dump()})

    def to_dict(self) -> dict:
        return self.model_dump(mode="json")

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


# Keys that moved to the inference section, as (old section, old key) -> new key.
MOVED_TO_INFERENCE = {
    ("model", "motion_readout"): "motion_readout",
    ("model", "flow_fit_robust_m"): "flow_fit_robust_m",
    ("model", "refine_passes"): "refine_passes",
    ("model", "mirror_average"): "mirror_average",
    ("model", "reverse_average"): "reverse_average",
    ("model", "encoder_dtype"): "encoder_dtype",
    ("model", "inference_weights"): "weights",
    ("preprocess", "inference_max_voxels"): "max_voxels",
}
# Removed keys and the value at which each changed nothing: an older checkpoint that holds that
# value loads as before (docs/configuration.md, "Removed keys").
REMOVED = {
    ("model", "bev_correlation"): 0,
    ("model", "pool_cells"): [1, 1],
    ("model", "head_negative_slope"): 0.0,
    ("model", "own_yaw_bias_deg"): 0.0,
    ("loss", "rotation_lever_m"): 0.0,
    ("loss", "range_alignment_moves_motion"): False,
    ("train", "relative_yaw_deg"): 0.0,
    ("train", "own_bias_pairs"): None,  # any value: it only measured, at the end of training
}


def migrate(data: dict, source: str) -> dict:
    """A config dict written by an older selfvoxelo (a checkpoint's stored config) in today's layout:
    moved keys go to their new section; a removed key is dropped where it held the value at which
    it changed nothing, and is a one-line ConfigError otherwise."""
    data = {key: dict(value) if isinstance(value, dict) else value for key, value in data.items()}
    inference = dict(data.get("inference", {}))
    for (section, key), new in MOVED_TO_INFERENCE.items():
        if key in data.get(section, {}):
            inference.setdefault(new, data[section].pop(key))
    for (section, key), neutral in REMOVED.items():
        if key not in data.get(section, {}):
            continue
        value = data[section].pop(key)
        cancelled = key == "own_yaw_bias_deg" and (inference.get("mirror_average") or inference.get("reverse_average"))
        if neutral is not None and value != neutral and not cancelled:
            raise ConfigError(
                f"{source}: {section}.{key} is {value!r}, an option this selfvoxelo no longer has "
                f"(docs/configuration.md, 'Removed keys'); use the release that wrote it"
            )
    if inference:
        data["inference"] = inference
    return data


def _describe(error: ValidationError) -> str:
    first = error.errors()[0]
    loc = tuple(str(part) for part in first["loc"])
    key = ".".join(loc) or "(top level)"
    message = first["msg"]
    if first["type"] == "extra_forbidden":
        message = "unknown key"
        if loc[:2] in MOVED_TO_INFERENCE:
            message += f" (now inference.{MOVED_TO_INFERENCE[loc[:2]]})"
        elif loc[:2] in REMOVED:
            message += " (removed: docs/configuration.md, 'Removed keys')"
    return f"{key}: {message}"


def config_from_dict(data: dict, source: str) -> Config:
    """Validate a plain dict; a fault is one ConfigError line naming `source` and the key."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping of sections, got {type(data).__name__}")
    try:
        return Config.model_validate(data)
    except ValidationError as error:
        raise ConfigError(f"{source}: {_describe(error)}") from None


def _merge(base: dict, override: dict) -> dict:
    out = dict(base)
    for key, value in override.items():
        out[key] = _merge(base[key], value) if isinstance(value, dict) and isinstance(base.get(key), dict) else value
    return out


def load_config(name_or_path: str | Path) -> Config:
    """A built-in config by name (`paper`, `small`, `small_sim_highways`) or a YAML file.

    A YAML file may start from another config with `base: small` (a built-in name or a path
    relative to the file) and give only the keys it changes."""
    return config_from_dict(_load_raw(name_or_path, set()), str(name_or_path))


def _load_raw(name_or_path: str | Path, seen: set) -> dict:
    text = str(name_or_path)
    path = Path(text)
    if text in BUILTIN_CONFIGS and not path.exists():
        source = f"built-in config {text!r}"
        raw = resources.files("selfvoxelo").joinpath("configs", f"{text}.yaml").read_text()
    elif path.is_file():
        source = str(path)
        raw = path.read_text()
    else:
        raise ConfigError(f"{text}: not a config file, nor a built-in config ({', '.join(BUILTIN_CONFIGS)})")
    try:
        data = yaml.safe_load(raw) or {}
    except yaml.YAMLError as error:
        raise ConfigError(f"{source}: not valid YAML ({str(error).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping of sections, got {type(data).__name__}")
    if "name" not in data:
        data = {**data, "name": path.stem}
    base = data.pop("base", None)
    if base is not None:
        if str(base) in seen:
            raise ConfigError(f"{source}: base {base!r} refers back to itself")
        base_path = base if str(base) in BUILTIN_CONFIGS else path.parent / str(base)
        data = _merge(_load_raw(base_path, seen | {text}), data)
    config_from_dict(data, source)  # name the file whose key is wrong
    return data
