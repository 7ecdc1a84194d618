"""SelfVoxeLONet: encoder, ego-motion regression, confidence decoder and flow heads together.

`net(prev, curr)` takes two VoxelBatches of B sweeps each (pair i = prev sweep i, curr sweep i)
and returns a NetOutput. Both sweeps go through the encoder as one batch of 2B (one set of kernel
maps, larger matmuls). For odometry, `encode` and `regress` let a caller keep the previous
sweep's BEV so each new frame costs one encoder pass and the regression head; `read_motion` then
reads the motion as the config says (regression head or rigid fit to the flow heads, flow_fit.py),
and `refined_motion` makes the config's further passes over the pair; `predict_motion` does a
whole pair from raw [N, 4] sweeps.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ..config import Config
from ..geometry import MIRROR_Y, inverse_pose, make_pose, mean_motion, nearest_rotation, so3_exp
from ..geometry.torch_ops import transform_points
from ..preprocess import VoxelBatch, as_tensor, voxelize_sweeps
from .confidence import ConfidenceDecoder
from .encoder import Encoding, VoxelEncoder
from .flow import Flow, FlowHead
from .flow_fit import motion_from_flows
from .regression import Motion, MotionRegressor
from .sparse import set_backend

ENCODER_STRIDE = 8


@dataclass
class NetOutput:
    quaternion: torch.Tensor  # [B, 4] unit (w, x, y, z), w >= 0
    translation: torch.Tensor  # [B, 3] metres: x_t = R x_{t-1} + t
    rotation: torch.Tensor  # [B, 3, 3]
    confidence_prev: torch.Tensor  # [V_prev] in (0, 1), aligned with prev's voxels
    confidence_curr: torch.Tensor  # [V_curr] in (0, 1), aligned with curr's voxels
    flows: list[Flow]  # one per flow head, at the cells curr occupies


def stack_pair(prev: VoxelBatch, curr: VoxelBatch) -> VoxelBatch:
    """One batch of 2B sweeps: prev's sweeps first, then curr's (batch index + B)."""
    if prev.batch_size != curr.batch_size or prev.grid != curr.grid:
        raise ValueError("prev and curr must hold the same number of sweeps on the same grid")
    shifted = curr.coords.clone()
    shifted[:, 0] += prev.batch_size
    return VoxelBatch(
        torch.cat([prev.features, curr.features]),
        torch.cat([prev.coords, shifted]),
        torch.cat([prev.counts, curr.counts]),
        2 * prev.batch_size,
        prev.grid,
    )


class SelfVoxeLONet(nn.Module):
    def __init__(self, config: Config):
        super().__init__()
        self.config = config
        cfg = config.model
        self.encoder = VoxelEncoder(cfg, config.preprocess.grid_shape)
        self.regressor = MotionRegressor(cfg)
        self.decoder = ConfidenceDecoder(cfg)
        self.flow_stages = tuple(cfg.flow_stages)
        self.flow_heads = nn.ModuleList(
            [FlowHead(cfg.trunk_channels[s], cfg.flow_head_channels) for s in self.flow_stages]
        )
        set_backend(self, cfg.sparse_backend)

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def encode(self, batch: VoxelBatch) -> Encoding:
        return self.encoder(batch)

    def regress(self, bev_prev: torch.Tensor, bev_curr: torch.Tensor) -> Motion:
        return self.regressor(bev_prev, bev_curr)

    def forward(self, prev: VoxelBatch, curr: VoxelBatch) -> NetOutput:
        B = prev.batch_size
        both = self.encode(stack_pair(prev, curr))
        motion = self.regress(both.bev[:B], both.bev[B:])
        confidence = self.decoder(both.levels)
        n_prev = prev.features.shape[0]
        flows = self.flows(motion, curr)
        return NetOutput(
            motion.quaternion, motion.translation, motion.rotation, confidence[:n_prev], confidence[n_prev:], flows
        )

    def flows(self, motion: Motion, curr: VoxelBatch) -> list[Flow]:
        return [
            head(motion.stage_maps[s], curr, ENCODER_STRIDE * 2 ** (s + 1))
            for head, s in zip(self.flow_heads, self.flow_stages)
        ]

    def read_motion(self, motion: Motion, curr: VoxelBatch | None) -> tuple[torch.Tensor, torch.Tensor]:
        """(R [B, 3, 3], t [B, 3]) as `model.motion_readout` says: the regression head's output, or
        the rigid fit (6-DoF or planar) to the flow heads (which needs the current sweep's voxels)."""
        readout = self.config.model.motion_readout
        if readout == "regression":
            return motion.rotation, motion.translation
        if curr is None:
            raise ValueError(f"motion_readout {readout} reads the flows at the current sweep's voxels: pass them")
        return motion_from_flows(
            self.flows(motion, curr),
            curr.batch_size,
            planar=readout == "flow_fit_planar",
            robust_m=self.config.model.flow_fit_robust_m,
        )

    def views(self, sweep: VoxelBatch) -> VoxelBatch:
        """What inference encodes of one sweep's voxels: the sweep, and with `model.mirror_average`
        its mirror image after it (a batch of 2)."""
        return stack_pair(sweep, sweep.mirrored_y()) if self.config.model.mirror_average else sweep

    def voxelize(self, points) -> VoxelBatch:
        """The voxels of one raw [N, 4] sweep (NumPy or tensor) as inference reads it: capped at
        `preprocess.inference_max_voxels` (training keeps `max_voxels`)."""
        return voxelize_sweeps([points], self.config.preprocess.for_inference(), self.device)

    @torch.no_grad()
    def encode_points(self, points) -> tuple[torch.Tensor, VoxelBatch]:
        """BEV [V, C, H, W] and voxels of the views (`views`) of one raw [N, 4] sweep (NumPy or
        tensor); keep both for the next pair."""
        views = self.views(self.voxelize(points))
        return self.encode(views).bev, views

    @torch.no_grad()
    def motion_from_bev(
        self,
        bev_prev: torch.Tensor,
        bev_curr: torch.Tensor,
        curr: VoxelBatch | None = None,
        prev: VoxelBatch | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(R [3, 3], t [3]) float64 with x_curr = R x_prev + t, one pass as the net reads it (the own
        yaw is `refined_motion`'s to take off) from the BEVs of the sweeps' views (`encode_points`);
        `curr`, the current sweep's views' voxels, is needed by the flow-fit readout only. R is made
        orthonormal in float64: a chain of float32 rotations drifts (net+mapping seeded by the flow
        fit was 0.53 % in town, 0.06 % from the same seeds orthonormalised, as small_gicp keeps its
        initial guess's error). Read mirrored too, the motion is the chordal mean of the reading and
        the mirrored reading mirrored back: what the net reads that does not turn with the scene
        (its own yaw, whatever it is on this pair) cancels. Read backwards too (`prev`, the previous
        sweep's views' voxels, then needed), the inverse of the motion from the current sweep to
        the previous one joins the mean: an own yaw cancels there as well, since the inverse turns
        it the other way."""
        cfg = self.config.model
        readings = [self.read_motion(self.regress(bev_prev, bev_curr), curr)]
        if cfg.reverse_average:
            readings.append(self.read_motion(self.regress(bev_curr, bev_prev), prev))
        motions = []
        for backwards, (R, t) in enumerate(readings):
            R, t = R.double().cpu().numpy(), t.double().cpu().numpy()
            for view in range(2 if cfg.mirror_average else 1):
                motion = make_pose(nearest_rotation(R[view]), t[view])
                motion = MIRROR_Y @ motion @ MIRROR_Y if view else motion
                motions.append(inverse_pose(motion) if backwards else motion)
        motion = mean_motion(*motions) if len(motions) > 1 else motions[0]
        return motion[:3, :3], motion[:3, 3]

    @torch.no_grad()
    def refined_motion(
        self,
        points_prev,
        bev_prev: torch.Tensor,
        bev_curr: torch.Tensor,
        curr: VoxelBatch,
        encode=None,
        read=None,
        own_bias: bool = True,
        prev: VoxelBatch | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """`motion_from_bev`, then `model.refine_passes - 1` more passes: the previous raw sweep
        moved by the motion so far (into the current sweep's frame, as training's shifted sweeps
        are made) is encoded again and the motion the net finds between it and the current sweep is
        added on. Why: a net that under-reads a motion by a share under-reads what is left by the
        same share, so passes shrink the shortfall geometrically (measured on a held-out town: yaw
        slope 0.81 -> 0.98 -> 1.01 over 1, 2, 3 passes); they converge to offset / slope, so a
        net's own offset grows where it is not taken off (README: then better for some nets and
        towns, worse for others).
        With `own_bias`, unless read mirrored or backwards too (`model.mirror_average`,
        `model.reverse_average`: there the own yaw cancels), the net's own yaw
        (`model.own_yaw_bias_deg`) is taken off the result, once: it is measured on the whole
        reading, passes and all (training/own_bias.py), because a later pass reads a nearly
        aligned pair, to which a net adds another own yaw than to a pair a frame apart (measured
        through two passes: -0.062 and -0.059 deg a frame, against -0.075 and -0.081 with one;
        taking the one-pass figure off each pass left one net -0.040 on a test town).
        `encode` and `read` stand in for `encode_points` and `motion_from_bev` (a caller that
        times them); `prev`, the previous sweep's views' voxels, is needed to read backwards."""
        cfg = self.config.model
        encode, read = encode or self.encode_points, read or self.motion_from_bev
        R, t = read(bev_prev, bev_curr, curr, prev)
        if cfg.refine_passes > 1:
            points_prev = as_tensor(points_prev, self.device)
        for _ in range(cfg.refine_passes - 1):
            bev_moved, moved = encode(moved_sweep(points_prev, R, t))
            dR, dt = read(bev_moved, bev_curr, curr, moved)
            R, t = nearest_rotation(dR @ R), dR @ t + dt
        if own_bias and cfg.own_yaw_bias_deg and not (cfg.mirror_average or cfg.reverse_average):
            R = so3_exp(np.array([0.0, 0.0, -np.radians(cfg.own_yaw_bias_deg)])) @ R
        return R, t

    @torch.no_grad()
    def predict_motion(self, points_prev, points_curr) -> tuple[np.ndarray, np.ndarray]:
        """(R [3, 3], t [3]) float64 between two raw [N, 4] sweeps, x_curr = R x_prev + t, with the
        config's refinement passes. Call eval() first for inference statistics."""
        bev_prev, prev = self.encode_points(points_prev)
        bev_curr, curr = self.encode_points(points_curr)
        return self.refined_motion(points_prev, bev_prev, bev_curr, curr, prev=prev)


def reading_with(net: SelfVoxeLONet, **keys) -> SelfVoxeLONet:
    """`net`'s weights read with these inference-only `model` keys changed: a shallow copy, whose
    submodules and weights are `net`'s, so `net` itself reads as before."""
    view = copy.copy(net)
    view.config = net.config.model_copy(update={"model": net.config.model.model_copy(update=keys)})
    return view


def read_plainly(net: SelfVoxeLONet) -> SelfVoxeLONet:
    """`net` read once a pair (`model.mirror_average` and `model.reverse_average` off): its own yaw
    is measured on that reading (read mirrored or backwards too, it cancels), and probes compare
    the readings."""
    return reading_with(net, mirror_average=False, reverse_average=False)


def moved_sweep(points: torch.Tensor, R: np.ndarray, t: np.ndarray) -> torch.Tensor:
    """[N, 4] sweep with its points moved by x -> R x + t (the intensity column kept)."""
    R_, t_ = (torch.as_tensor(v, dtype=points.dtype, device=points.device) for v in (R, t))
    return torch.cat([transform_points(R_, t_, points[:, :3]), points[:, 3:]], dim=1)
