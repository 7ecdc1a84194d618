"""Typed configuration: pydantic models with unknown keys refused, loaded from built-in names or YAML.

`Config` has one section per part of the system (`preprocess`, `model`, `loss`, `train`)
and a `name`. The code's defaults are the paper's sizes; `configs/paper.yaml` spells them out and
`configs/small.yaml` is the light model for 2-core CPU training.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .errors import ConfigError

BUILTIN_CONFIGS = ("paper", "small")

Vec3 = tuple[float, float, float]


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class PreprocessConfig(Section):
    """Range image, normals and voxel grid (Sec. 3.1)."""

    range_rows: int = 64
    range_cols: int = 1024
    fov_up_deg: float = 3.0
    fov_down_deg: float = -25.0
    normal_reach: int = 2  # pixels looked past an empty neighbour pixel
    normal_max_gap_m: float = 1.0  # a neighbour farther than max(gap_m, gap_rel * range) is across an edge
    normal_max_gap_rel: float = 0.1
    voxel_size: Vec3 = (0.1, 0.1, 0.2)
    extent_min: Vec3 = (-70.4, -38.4, -3.0)
    extent_max: Vec3 = (70.4, 38.4, 5.0)
    max_voxels: int = 40000
    # Read at inference only: a sweep's voxel means are the same whatever the cap, which decides how
    # many of them (the nearest) a sweep keeps, so weights trained at one cap read sweeps at another.
    inference_max_voxels: int | None = Field(
        None, ge=1, description="the voxel cap odometry reads sweeps with (None: max_voxels, as training)"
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

    def for_inference(self) -> PreprocessConfig:
        """This config as odometry reads sweeps: capped at `inference_max_voxels` where it is set."""
        if self.inference_max_voxels is None:
            return self
        return self.model_copy(update={"max_voxels": self.inference_max_voxels})

    @property
    def grid_shape(self) -> tuple[int, int, int]:
        """Cells along (z, y, x)."""
        cells = [round((hi - lo) / s) for lo, hi, s in zip(self.extent_min, self.extent_max, self.voxel_size)]
        return (cells[2], cells[1], cells[0])


class ModelConfig(Section):
    """Network sizes (Sec. 3.1-3.3)."""

    sparse_backend: Literal["torch", "spconv"] = "torch"
    input_scale_m: float = 10.0  # voxel coordinates enter the net divided by this
    voxel_offsets: bool = False  # also feed each mean point's offset from its cell centre
    encoder_channels: tuple[int, int, int, int] = (16, 32, 64, 64)
    encoder_blocks: int = 2  # SubM convs per level after its (strided) entry conv
    bev_channels: int = 64  # 1x1 conv after folding z into channels, per sweep
    bev_coordinates: bool = False  # add each BEV cell's x, y as two channels before the trunk
    bev_correlation: int = 0  # radius r: (2r+1)^2 channels of BEV(t-1) . shifted BEV(t)
    trunk_channels: tuple[int, ...] = (64, 128, 256)  # one stride-2 ResNet stage each
    trunk_blocks: int = 1  # residual blocks per stage
    flow_stages: tuple[int, ...] = (0, 1)  # trunk stages with a scene-flow head
    flow_head_channels: int = 32
    fc_channels: int = 256
    pool_cells: tuple[int, int] = (1, 1)  # trunk output average-pooled to rows x cols, then flattened
    head_negative_slope: float = 0.0  # of the fully connected hidden layer's leaky ReLU (0: ReLU)
    motion_readout: Literal["regression", "flow_fit", "flow_fit_planar"] = Field(
        "regression",
        description="the motion used for odometry: the regression head's (the paper's), or a rigid "
        "fit to the flow heads' flows (model/flow_fit.py), 6-DoF or planar (a yaw and a translation, pitch and "
        "roll held at zero); training is the same either way",
    )
    flow_fit_robust_m: float = Field(
        0.0,
        ge=0.0,
        description="at inference, refit the flow-fit readout three "
        "times with each cell weighted by a Cauchy loss of this scale (m) on its "
        "residual (model/flow_fit.py; not in the paper); 0: plain least squares, as "
        "training fits",
    )
    mirror_average: bool = Field(
        False,
        description="at inference, read each pair also mirrored (each sweep's voxels "
        "y -> -y, encoded in the same batch; the grid must be symmetric about y = 0) and "
        "average the two motions, the mirrored one mirrored back, at every pass (not in the "
        "paper): whatever the net reads that does not turn with the scene cancels, so "
        "own_yaw_bias_deg is not taken off, and the readings' noise partly does; about 1.7 "
        "times the encoder's time",
    )
    reverse_average: bool = Field(
        False,
        description="at inference, read each pair also backwards (the current "
        "sweep first) and average the inverse of that motion in, at every pass (not in "
        "the paper; training reverses half its pairs, so the net knows such pairs): the "
        "encodings are the same, so it costs one more regression and flow fit a pass",
    )
    refine_passes: int = Field(
        1,
        ge=1,
        le=10,
        description="passes of the network over each pair at inference "
        "(not in the paper): each pass after the first moves the previous sweep by the motion "
        "found so far and adds what the network finds left. A net that sees 0.8 of a yaw "
        "then finds 0.8 of the rest, but passes also multiply an offset left in (measured "
        "so: better on 6 of 9 town-and-net pairs, worse on 3; with own_yaw_bias_deg measured "
        "through the passes, better on every pair scored, README); each pass costs one more "
        "encoding of a sweep. `small` makes 2, the paper's config 1",
    )

    encoder_dtype: Literal["float32", "bfloat16"] = Field(
        "float32",
        description="the encoder's levels 1-3 at inference (eval mode): bfloat16 runs their matmuls "
        "~10x faster on CPUs with AMX and on recent GPUs, features rounded to 8 mantissa bits with float32 sums "
        "(level 0, which reads the points' coordinates, and everything after the encoder stay float32; training "
        "is float32 either way)",
    )
    inference_weights: Literal["average", "last"] = Field(
        "average",
        description="the weights odometry reads from a checkpoint: the moving average that training "
        "keeps when train.ema_decay is set ('average'; the last step's weights where a checkpoint has none), or "
        "the last step's",
    )
    own_yaw_bias_deg: float = Field(
        0.0,
        description="a yaw (deg, x_t = R x_{t-1} + t) the network reads whatever "
        "the scene, subtracted from its motion at inference, after the refine_passes "
        "it was measured with (not in the paper). Training measures it at its end by "
        "mirror symmetry on the training pairs (train.own_bias_pairs; "
        "training/own_bias.py), without ground truth",
    )

    @model_validator(mode="after")
    def _flow_stages_exist(self):
        if len(self.flow_stages) < 1 or any(not 0 <= s < len(self.trunk_channels) for s in self.flow_stages):
            raise ValueError(f"flow_stages {self.flow_stages} must name stages 0..{len(self.trunk_channels) - 1}")
        if self.bev_correlation < 0:
            raise ValueError(f"bev_correlation {self.bev_correlation} must be a radius in cells, 0 for none")
        if min(self.pool_cells) < 1:
            raise ValueError(f"pool_cells {self.pool_cells} must be at least one row and one column")
        return self


class LossConfig(Section):
    """The self-supervised objective (Sec. 3.2-3.3, Eq. 2-10) and the ablation switches of Table 3."""

    motion: Literal["regression", "flow_fit"] = Field(
        "regression",
        description="the motion the losses score: the regression head's (the paper's), or the rigid "
        "fit to the flow heads, which trains the flows through the fit (the regression head then learns nothing)",
    )
    spherical: bool = Field(True, description="L_sr on (off: no reprojection term)")
    euclidean: bool = Field(False, description="use L_eu instead of L_sr (ablation)")
    range_alignment: bool = True
    range_alignment_moves_motion: bool = Field(
        False,
        description="let L_ra's gradient reach the motion too; off, it "
        "trains the confidences only (its use in the paper), since range "
        "residuals of nearest neighbours pull the motion towards zero",
    )
    transformation_residual: bool = True
    flow_supervision: bool = True
    confidence: bool = Field(True, description="weight matches by predicted confidences (off: all 1)")
    w_sr: float = 1.0
    w_ra: float = 1.0
    w_tr: float = 1.0
    w_fs: float = Field(
        0.1,
        description="L_fs shares u_alpha with L_tr's translation; at 1 the young flow heads' "
        "large errors would set alpha and mute the translation residual",
    )
    gamma: float = Field(0.05, description="weight of -log M in L_ra")
    epsilon: float = Field(0.1, description="added to normalised ICP weights (paper Eq. 8)")
    rotation_lever_m: float = Field(
        0.0,
        ge=0.0,
        description="L_tr's rotation residual as the displacement it makes "
        "at this many metres, L^2 |R* - R|_F^2 (not in the paper; 0: the paper's "
        "|R* - R|_F^2, in which a 0.06 deg yaw error is 2e-6 against 1e-2 for a 10 cm "
        "translation error, so a heading bias that ICP sees hardly pulls)",
    )
    icp_iterations: int = Field(6, description="Gauss-Newton steps of the ICP residual ('a few')")
    icp_max_distance: float = Field(
        1.5,
        description="metres; farther ICP matches are left out (a young network "
        "is off by about a metre on skip-one pairs)",
    )
    flow_head_weights: tuple[float, ...] = (1.0, 0.5)


Metres = Annotated[float, Field(ge=0.0)]


class TrainConfig(Section):
    """The training loop (AdamW with a one-cycle schedule)."""

    seed: int = 0
    batch_size: int = Field(2, ge=1, description="pairs per optimiser step (per rank)")
    max_steps: int = Field(
        3000, ge=1, description="length of the one-cycle schedule; with --minutes, the most steps the budget may plan"
    )
    lr: float = 1e-3
    uncertainty_lr: float = Field(
        1e-3,
        gt=0.0,
        description="learning rate of the uncertainty weights s "
        "(u(l) = exp(-s) l + s), without weight decay. Measured: at 0.05 the rotation "
        "term's weight exp(-s) passed 4000 within 500 steps, before the net could "
        "predict rotation, and the trunk collapsed to a constant output",
    )
    weight_decay: float = 1e-4
    pct_start: float = 0.1
    grad_clip: float = 10.0
    gaps: tuple[int, ...] = Field((1, 2), description="pairs (t - gap, t): consecutive and skip-one")
    max_yaw_deg: float = Field(5.0, description="random rotation of both sweeps of a pair about z")
    relative_yaw_deg: float = Field(
        0.0,
        ge=0.0,
        description="random extra yaw of the current sweep alone, "
        "uniform in +-this many degrees (not in the paper): widens the pairs' yaw "
        "beyond a mostly straight drive's",
    )
    relative_shift_m: tuple[Metres, Metres] = Field(
        (0.0, 0.0),
        description="random shift of the current sweep "
        "alone, uniform in +-these many metres in x and in y (not in "
        "the paper): sideways motion, which a car never makes, so that "
        "the flow heads learn to see it",
    )
    mirror_pairs: float = Field(
        0.0,
        ge=0.0,
        le=1.0,
        description="share of pairs mirrored (y -> -y, both sweeps; not "
        "in the paper): a town driven on the right then turns both ways alike",
    )
    point_dropout: float = Field(0.1, ge=0.0, lt=1.0, description="share of points dropped per sweep")
    reverse_pairs: float = Field(
        0.5,
        ge=0.0,
        le=1.0,
        description="share of pairs fed as (t, t - gap): without "
        "them every pair moves forwards and a net can learn the usual speed of a street",
    )
    ema_decay: float = Field(
        0.0,
        ge=0.0,
        lt=1.0,
        description="decay of a moving average of the weights kept "
        "beside them (not in the paper; 0: none). Checkpoints store it, odometry and "
        "validation read it (model.inference_weights)",
    )
    workers: int = Field(1, ge=0, description="DataLoader workers doing the CPU preprocessing")
    checkpoint_every: int = Field(100, ge=1, description="steps between last.pt writes")
    validate_every: int = Field(500, ge=0, description="steps between validations (also at each epoch end)")
    validation_frames: int = Field(300, ge=2, description="frames of the held-out sequence scored")
    validation_score: Literal["auto", "t_rel", "icp_drift", "loss"] = Field(
        "auto",
        description="how validation ranks checkpoints (lower is better): t_rel, the KITTI metric "
        "against the held-out sequence's poses; icp_drift, the drift over a 450 m segment that the mean "
        "of point-to-plane ICP's corrections of the net's motions would make (no ground truth read); "
        "loss, the self-supervised loss at fixed weights (no ground truth read); auto: t_rel where the "
        "sequence has poses, else icp_drift",
    )
    validation_pairs: int = Field(
        48, ge=1, description="pairs scored by icp_drift and loss, evenly spaced over validation_frames"
    )
    own_bias_pairs: int = Field(
        120,
        ge=0,
        description="consecutive training pairs, evenly spaced, read as they "
        "are and mirrored at the end of training to measure the net's own yaw "
        "(model.own_yaw_bias_deg, written into last.pt and best.pt); 0: not measured",
    )


class Config(Section):
    name: str = "custom"
    preprocess: PreprocessConfig = PreprocessConfig()
    model: ModelConfig = ModelConfig()
    loss: LossConfig = LossConfig()
    train: TrainConfig = TrainConfig()

    @model_validator(mode="after")
    def _readout_was_trained(self):
        if self.loss.motion == "flow_fit" and self.model.motion_readout == "regression":
            raise ValueError(
                "loss.motion flow_fit trains the flow heads, not the regression head: "
                "model.motion_readout must be flow_fit (or flow_fit_planar) too"
            )
        loss = self.loss
        if not (
            loss.spherical
            or loss.euclidean
            or loss.range_alignment
            or loss.transformation_residual
            or loss.flow_supervision
        ):
            raise ValueError(
                "every loss term is off (loss.spherical, euclidean, range_alignment, "
                "transformation_residual, flow_supervision): nothing would train"
            )
        y_low, y_high = self.preprocess.extent_min[1], self.preprocess.extent_max[1]
        if self.model.mirror_average and abs(y_low + y_high) > 1e-9:
            raise ValueError(
                f"model.mirror_average mirrors the voxels about y = 0, but the grid's y extent "
                f"({y_low:g}..{y_high:g} m) is not symmetric about it"
            )
        if loss.flow_supervision and len(loss.flow_head_weights) < len(self.model.flow_stages):
            raise ValueError(
                f"loss.flow_head_weights has {len(loss.flow_head_weights)} weight(s) for "
                f"{len(self.model.flow_stages)} flow heads (model.flow_stages)"
            )
        return self

    def to_dict(self) -> dict:
        return self.model_dump(mode="json")

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


def _describe(error: ValidationError) -> str:
    first = error.errors()[0]
    key = ".".join(str(part) for part in first["loc"]) or "(top level)"
    message = first["msg"]
    if first["type"] == "extra_forbidden":
        message = "unknown key"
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
    """A built-in config by name (`paper`, `small`) or a YAML file.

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
