"""Method `net`: the trained SelfVoxeLO network as a two-frame odometry method.

Each sweep is preprocessed and encoded once; its bird's-eye-view encoding is kept for the next
pair, so a frame costs one encoding and the readout (`selfvoxelo.inference`), and each further
pass one more of both. The network predicts x_t = R x_{t-1} + t; the pipeline's motion
inv(T_{t-1}) T_t is its inverse. The options name the checkpoint and may override any of its
inference settings.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import torch
from pydantic import Field, ValidationError, create_model

from ..config import InferenceConfig
from ..devices import torch_device
from ..errors import ConfigError
from ..geometry import inverse_pose, make_pose
from ..inference import EncodedSweep, MotionPredictor
from ..model.network import SelfVoxeLONet
from .method import (
    NOMINAL_INTERVAL_S,
    DeskewOptions,
    MethodOptions,
    OdometryMethod,
    Runtime,
    SweepUnusable,
    register_method,
)
from .timing import StageTimer

# Fewer voxels than this inside the network's grid and a sweep says nothing of the motion.
MIN_VOXELS = 10


def inference_overrides(defaults: dict | None = None) -> dict:
    """Pydantic field definitions: every inference setting as an option, None meaning the checkpoint's
    (or `defaults`' value where it names the key)."""
    defaults = defaults or {}
    fields = {}
    for key, field in InferenceConfig.model_fields.items():
        default = defaults.get(key)
        said = "None, the checkpoint's" if key not in defaults else repr(default)
        constrained = Annotated[(field.annotation, *field.metadata)] if field.metadata else field.annotation
        fields[key] = (constrained | None, Field(default, description=f"{field.description} [option default: {said}]"))
    return fields


NetOptions = create_model(
    "NetOptions",
    __base__=DeskewOptions,
    __doc__="The checkpoint, and inference settings that override its own.",
    checkpoint=(Path | None, Field(None, description="network checkpoint (None: the shipped model)")),
    **inference_overrides(),
)


def read_with(net: SelfVoxeLONet, options: MethodOptions) -> MotionPredictor:
    """The network read with its checkpoint's inference settings, overridden by the options that
    are set; a combination the config refuses is one line."""
    changes = {key: value for key in InferenceConfig.model_fields if (value := getattr(options, key)) is not None}
    try:
        return MotionPredictor(net.eval()).with_settings(**changes)
    except ValidationError as error:
        message = error.errors()[0]["msg"].removeprefix("Value error, ")
        raise ConfigError(f"inference options {changes}: {message}") from None


@register_method("net", NetOptions, "the trained network alone, two frames at a time")
class NetworkOdometry(OdometryMethod):
    name = "net"
    uses_device = True

    def __init__(self, options: MethodOptions | None = None, runtime: Runtime | None = None, net=None):
        super().__init__(options or NetOptions(), runtime or Runtime())
        from ..model.checkpoint import load_model
        from ..zoo import shipped_model

        self.checkpoint = None  # a network given in memory
        if net is None:
            self.checkpoint = Path(self.options.checkpoint) if self.options.checkpoint else shipped_model()
            net = load_model(self.checkpoint, device=torch_device(self.runtime.device))
        elif self.options.checkpoint is not None:
            raise ConfigError("method net: give a checkpoint or a network in memory, not both")
        self.predictor = read_with(net, self.options)
        self._previous: EncodedSweep | None = None

    def settings(self) -> dict:
        return {"architecture": self.predictor.config.model.model_dump(mode="json")}

    def resolved_options(self) -> dict:
        """The options with every inference setting as read: what reproduces this run, even if the
        checkpoint's own settings change later."""
        return {
            **self.options.model_dump(mode="json"),
            "checkpoint": str(self.checkpoint) if self.checkpoint else None,
            **self.predictor.settings.model_dump(mode="json"),
        }

    def reset(self) -> None:
        self._previous = None

    @torch.no_grad()
    def encode(self, points: np.ndarray, timer: StageTimer) -> EncodedSweep:
        voxels = self.predictor.voxels(points, timer)
        if voxels.features.shape[0] < MIN_VOXELS * voxels.batch_size:
            raise SweepUnusable(
                f"only {voxels.features.shape[0] // voxels.batch_size} voxels inside the network's grid"
            )
        return self.predictor.encode_voxels(points, voxels, timer)

    def predict(self, previous: EncodedSweep, current: EncodedSweep, timer: StageTimer) -> np.ndarray:
        """Pose-graph motion inv(T_{t-1}) T_t between two encoded sweeps."""
        R, t = self.predictor.motion(previous, current, timer)
        return inverse_pose(make_pose(R, t))

    def pair_motion(self, points_prev: np.ndarray, points_curr: np.ndarray, timer: StageTimer):
        """(pose-graph motion, previous sweep's voxels, current sweep's voxels) of a standalone pair,
        outside the sequence this method registers; SweepUnusable where a sweep has hardly any voxels."""
        previous, current = self.encode(points_prev, timer), self.encode(points_curr, timer)
        return self.predict(previous, current, timer), previous.voxels.sweep(0), current.voxels.sweep(0)

    def register(
        self,
        points: np.ndarray,
        timer: StageTimer,
        prior: np.ndarray | None = None,
        interval_s: float = NOMINAL_INTERVAL_S,
    ) -> np.ndarray | None:
        current = self.encode(points, timer)
        previous, self._previous = self._previous, current
        if previous is None:
            return None
        return self.predict(previous, current, timer)
