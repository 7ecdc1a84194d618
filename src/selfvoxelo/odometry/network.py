"""Method `net`: the trained SelfVoxeLO network as a two-frame odometry method.

Each sweep is preprocessed and encoded once; its bird's-eye-view encoding is kept for the next
pair, so a frame costs one encoder pass and the regression head (with the flow-fit readout, also
the flow heads and a 3 x 3 SVD: `model.motion_readout`), and each refinement pass
(`model.refine_passes`) one more of both; with `model.mirror_average`, each sweep's voxels are
also mirrored (y -> -y) and encoded in the same batch, and the pair read both ways. The network
predicts x_t = R x_{t-1} + t; the pipeline's motion inv(T_{t-1}) T_t is its inverse.
"""

from __future__ import annotations

import os
import sysconfig
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from ..devices import torch_device
from ..errors import ConfigError
from ..geometry import inverse_pose, make_pose
from .method import NOMINAL_INTERVAL_S, OdometryMethod, RegistrationFailed, register_method
from .timing import StageTimer

if TYPE_CHECKING:
    from ..preprocess import VoxelBatch

SHIPPED_MODEL = Path(__file__).resolve().parents[3] / "models" / "selfvoxelo-small-sim.pt"
# A checkout (the editable install of `make venv`) reads the model from the repository; a wheel
# carries it as a data file (pyproject's data-files), which pip puts under the install scheme's
# data folder: the environment's prefix, /usr/local on Debian's system Python, or the user base.
SHIPPED_MODEL_PLACES = (
    SHIPPED_MODEL,
    *(
        Path(sysconfig.get_path("data", scheme)) / "share" / "selfvoxelo" / "models" / SHIPPED_MODEL.name
        for scheme in (sysconfig.get_default_scheme(), f"{os.name}_user")
    ),
)


def resolve_checkpoint(checkpoint: str | Path | None) -> Path:
    if checkpoint:
        return Path(checkpoint)
    for place in SHIPPED_MODEL_PLACES:
        if place.is_file():
            return place
    raise ConfigError(
        f"method net needs --checkpoint (no shipped model found at {' or '.join(str(p) for p in SHIPPED_MODEL_PLACES)})"
    )


def synchronize(device: torch.device) -> None:
    """Wait for queued CUDA work so a stage's time is its own."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class NetworkOdometry(OdometryMethod):
    name = "net"

    def __init__(self, checkpoint: str | Path | None = None, device: str = "cpu", model=None, **_ignored):
        from ..model.checkpoint import load_model

        self.device = next(model.parameters()).device if model is not None else torch_device(device)
        self.checkpoint = None if model is not None else resolve_checkpoint(checkpoint)
        self.model = model if model is not None else load_model(self.checkpoint, device=self.device)
        self.model.eval()
        self._previous = None

    def settings(self) -> dict:
        return {
            "checkpoint": str(self.checkpoint) if self.checkpoint else "(in memory)",
            "config": self.model.config.to_dict(),
            "device": str(self.device),
        }

    def reset(self) -> None:
        self._previous = None

    @torch.no_grad()
    def encode(self, points: np.ndarray, timer: StageTimer) -> tuple[torch.Tensor, VoxelBatch]:
        """BEV and voxels of the sweep's views (`SelfVoxeLONet.views`: with `model.mirror_average`,
        the sweep and its mirror image, encoded as one batch)."""
        with timer.stage("voxelize"):
            batch = self.model.voxelize(points)
            views = self.model.views(batch)
            synchronize(self.device)
        if batch.features.shape[0] < 10:
            raise RegistrationFailed(f"only {batch.features.shape[0]} voxels inside the network's grid")
        with timer.stage("features"):
            bev = self.model.encode(views).bev
            synchronize(self.device)
        return bev, views

    @torch.no_grad()
    def predict(self, previous: tuple, current: tuple, timer: StageTimer) -> np.ndarray:
        """Pose-graph motion inv(T_{t-1}) T_t from the previous sweep's (raw points, BEV, voxels) and
        the current sweep's (BEV, voxels) (`encode`). A refinement pass's encoding is timed as the
        stages of a sweep's."""
        points_prev, bev_prev, prev = previous
        bev_curr, curr = current

        def read(bev_a, bev_b, voxels_b, voxels_a):
            with timer.stage("regression"):
                return self.model.motion_from_bev(bev_a, bev_b, voxels_b, voxels_a)

        R, t = self.model.refined_motion(
            points_prev,
            bev_prev,
            bev_curr,
            curr,
            encode=lambda points: self.encode(points, timer),
            read=read,
            prev=prev,
        )
        return inverse_pose(make_pose(R, t))

    def pair_motion(self, points_prev: np.ndarray, points_curr: np.ndarray, timer: StageTimer):
        """(pose-graph motion, previous voxels, current voxels) of a standalone pair of sweeps, outside
        the sequence this method registers; RegistrationFailed where a sweep has hardly any voxels."""
        bev_prev, prev = self.encode(points_prev, timer)
        bev_curr, curr = self.encode(points_curr, timer)
        motion = self.predict((points_prev, bev_prev, prev), (bev_curr, curr), timer)
        return motion, prev.sweep(0), curr.sweep(0)

    def register(
        self,
        points: np.ndarray,
        timer: StageTimer,
        prior: np.ndarray | None = None,
        interval_s: float = NOMINAL_INTERVAL_S,
    ) -> np.ndarray | None:
        try:
            current = self.encode(points, timer)
        except RegistrationFailed:
            self._previous = None
            raise
        previous, self._previous = self._previous, (points, *current)
        if previous is None:
            return None
        return self.predict(previous, current, timer)


register_method("net")(NetworkOdometry)
