"""The test-time procedure: how odometry reads the motion between two sweeps from a trained network.

`MotionPredictor` holds a network and an `InferenceConfig` (a checkpoint's `inference` section,
or another one: the weights serve any). One reading of a pair is the readout (the regression head,
or a rigid fit to the flow heads), made orthonormal in float64; with `mirror_average` the pair is
also read mirrored (its voxels y -> -y, encoded in the same batch as the sweep) and with
`reverse_average` backwards (the current sweep first), and the motions are averaged (chordal
mean): what the net reads whatever the scene cancels. With `refine_passes` > 1, each later pass
moves the previous sweep by the motion found so far and adds what the net finds left: a net that
reads a share of a motion reads the same share of the rest. Not in the paper; the measurements are
in docs/findings.md.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np
import torch

from .config import InferenceConfig
from .geometry import MIRROR_Y, inverse_pose, make_pose, mean_motion, nearest_rotation
from .geometry.torch_ops import transform_points
from .model.flow_fit import motion_from_flows
from .model.network import SelfVoxeLONet, stack_pair
from .model.regression import Motion
from .preprocess import VoxelBatch, as_tensor, voxelize_sweeps


@dataclass
class EncodedSweep:
    """A sweep as the predictor keeps it for the next pair."""

    points: np.ndarray | torch.Tensor  # the raw [N, 4] sweep, which a later pass moves
    voxels: VoxelBatch  # what was encoded: the sweep, and with mirror_average its mirror image after it
    bev: torch.Tensor  # [copies, C, H, W]


class _NoTimer:
    """Stands in for odometry's StageTimer where nothing is timed."""

    def stage(self, name: str):
        return contextlib.nullcontext()


NO_TIMER = _NoTimer()


class MotionPredictor:
    """(R, t) with x_curr = R x_prev + t, float64, between two sweeps, as `settings` say."""

    def __init__(self, net: SelfVoxeLONet, settings: InferenceConfig | None = None):
        self.net = net
        self.config = net.config if settings is None else net.config.with_inference(**settings.model_dump())
        self.settings = self.config.inference
        self.preprocess = self.config.inference_preprocess()
        self.dtype = getattr(torch, self.settings.encoder_dtype)

    def with_settings(self, **changes) -> MotionPredictor:
        """The same network read with some inference settings changed."""
        return MotionPredictor(self.net, self.settings.model_copy(update=changes))

    @property
    def device(self) -> torch.device:
        return self.net.device

    def _sync(self) -> None:
        if self.device.type == "cuda":  # a stage's time is its own, not queued work's
            torch.cuda.synchronize(self.device)

    def voxels(self, points, timer=None) -> VoxelBatch:
        """The voxels encoded for one raw [N, 4] sweep (NumPy or tensor): the sweep capped at
        `max_voxels`, and with `mirror_average` its mirror image after it (a batch of 2)."""
        with (timer or NO_TIMER).stage("voxelize"):
            sweep = voxelize_sweeps([points], self.preprocess, self.device)
            voxels = stack_pair(sweep, sweep.mirrored_y()) if self.settings.mirror_average else sweep
            self._sync()
        return voxels

    @torch.no_grad()
    def encode_voxels(self, points, voxels: VoxelBatch, timer=None) -> EncodedSweep:
        with (timer or NO_TIMER).stage("features"):
            bev = self.net.encode(voxels, self.dtype).bev
            self._sync()
        return EncodedSweep(points, voxels, bev)

    def encode(self, points, timer=None) -> EncodedSweep:
        return self.encode_voxels(points, self.voxels(points, timer), timer)

    def _readout(self, motion: Motion, curr: VoxelBatch) -> tuple[torch.Tensor, torch.Tensor]:
        readout = self.settings.motion_readout
        if readout == "regression":
            return motion.rotation, motion.translation
        flows = self.net.flows(motion, curr)
        return motion_from_flows(
            flows, curr.batch_size, planar=readout == "flow_fit_planar", robust_m=self.settings.flow_fit_robust_m
        )

    @torch.no_grad()
    def read_once(self, prev: EncodedSweep, curr: EncodedSweep, timer=None) -> tuple[np.ndarray, np.ndarray]:
        """One pass: the reading, averaged with the mirrored and backwards readings where the settings
        say. R is made orthonormal in float64, for a chain of float32 rotations drifts."""
        with (timer or NO_TIMER).stage("regression"):
            if self.settings.reverse_average:  # both directions in one batch: larger convolutions
                copies = prev.bev.shape[0]
                both = self.net.regress(torch.cat([prev.bev, curr.bev]), torch.cat([curr.bev, prev.bev]))
                R, t = self._readout(both, stack_pair(curr.voxels, prev.voxels))
                readings = [(R[:copies], t[:copies]), (R[copies:], t[copies:])]
            else:
                readings = [self._readout(self.net.regress(prev.bev, curr.bev), curr.voxels)]
            motions = []
            for backwards, (R, t) in enumerate(readings):
                R, t = R.double().cpu().numpy(), t.double().cpu().numpy()
                for copy in range(2 if self.settings.mirror_average else 1):
                    motion = make_pose(nearest_rotation(R[copy]), t[copy])
                    motion = MIRROR_Y @ motion @ MIRROR_Y if copy else motion
                    motions.append(inverse_pose(motion) if backwards else motion)
            motion = mean_motion(*motions) if len(motions) > 1 else motions[0]
        return motion[:3, :3], motion[:3, 3]

    @torch.no_grad()
    def motion(self, prev: EncodedSweep, curr: EncodedSweep, timer=None) -> tuple[np.ndarray, np.ndarray]:
        """Every pass over the pair; a later pass's encoding of the moved sweep is timed as a sweep's."""
        R, t = self.read_once(prev, curr, timer)
        points_prev = as_tensor(prev.points, self.device) if self.settings.refine_passes > 1 else None
        for _ in range(self.settings.refine_passes - 1):
            moved = self.encode(moved_sweep(points_prev, R, t), timer)
            dR, dt = self.read_once(moved, curr, timer)
            R, t = nearest_rotation(dR @ R), dR @ t + dt
        return R, t

    @torch.no_grad()
    def predict(self, points_prev, points_curr) -> tuple[np.ndarray, np.ndarray]:
        """The motion between two raw [N, 4] sweeps. Call eval() on the network first."""
        return self.motion(self.encode(points_prev), self.encode(points_curr))


def moved_sweep(points: torch.Tensor, R: np.ndarray, t: np.ndarray) -> torch.Tensor:
    """[N, 4] sweep with its points moved by x -> R x + t (the intensity column kept)."""
    R_, t_ = (torch.as_tensor(v, dtype=points.dtype, device=points.device) for v in (R, t))
    return torch.cat([transform_points(R_, t_, points[:, :3]), points[:, 3:]], dim=1)
