"""How much point-to-plane ICP would still correct a motion estimate: a score that needs no ground truth.

The previous sweep's voxel means are moved by the estimated motion onto the current sweep's, and
L_tr's Gauss-Newton ICP (no confidences) finds the correction C = (dR, dt) that remains. Where ICP
is right, C is the estimate's own error inv(M_true) M_est, so the corrections' mean is its
systematic error, the part that accumulates into drift: a translation bias b and a heading bias h
a frame make, over a segment of L metres driven at d metres a frame, a relative error of about
|b| / d + h L / (2 d) (the heading's lateral error grows with the square of the distance). A
heading bias of 0.06 deg a frame makes 36 % over KITTI's mean segment, 450 m, at 0.65 m a frame,
and the losses hardly see it: in L_tr's |R* - R|_F^2 it is 2e-6 against 1e-2 for a 10 cm
translation error. How well the score ranks nets is in docs/findings.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ..geometry import yaw_deg
from ..geometry.torch_ops import transform_points
from ..losses.transformation_residual import icp_residual

ITERATIONS = 10
MAX_DISTANCE_M = 1.5
SEGMENT_M = 450.0  # the mean of the KITTI metric's segment lengths, 100-800 m
MIN_STEP_M = 0.1  # below this the car stands, and a relative drift means nothing


@dataclass(frozen=True)
class IcpCorrection:
    displacement_m: float  # mean |dR p + dt - p| over the moved points
    yaw_deg: float  # heading of dR, counter-clockwise positive
    translation: tuple[float, float, float]  # dt, in the current sensor's frame
    step_m: float  # the corrected motion's length: ICP's reading of the step


@torch.no_grad()
def icp_correction(
    prev_points: torch.Tensor, curr_points: torch.Tensor, curr_normals: torch.Tensor, motion: np.ndarray
) -> IcpCorrection:
    """ICP's remaining correction of `prev_points` [N, 3] moved by the pose-graph `motion`
    (inv(T_{t-1}) T_t, so the points move by its inverse) onto `curr_points` with their normals."""
    to_curr = torch.as_tensor(np.linalg.inv(motion), dtype=torch.float32, device=prev_points.device)
    moved = transform_points(to_curr[:3, :3], to_curr[:3, 3], prev_points)
    residual = icp_residual(moved, curr_points, curr_normals, iterations=ITERATIONS, max_distance=MAX_DISTANCE_M)
    src = moved.double()
    corrected = transform_points(residual.rotation.double(), residual.translation.double(), src)
    displacement = (corrected - src).norm(dim=1).mean()
    correction = np.eye(4)
    correction[:3, :3] = residual.rotation.cpu().numpy()  # one 4 x 4 to the host a pair
    correction[:3, 3] = residual.translation.cpu().numpy()
    corrected_motion = motion @ np.linalg.inv(correction)
    return IcpCorrection(
        float(displacement),
        yaw_deg(correction),
        tuple(float(v) for v in correction[:3, 3]),
        float(np.linalg.norm(corrected_motion[:3, 3])),
    )


def systematic_drift(corrections: list[IcpCorrection], segment_m: float = SEGMENT_M) -> float:
    """Relative error (%) that the corrections' mean error would make over `segment_m` metres."""
    step = max(float(np.mean([c.step_m for c in corrections])), MIN_STEP_M)
    bias = float(np.linalg.norm(np.mean([c.translation for c in corrections], axis=0)))
    heading = abs(math.radians(float(np.mean([c.yaw_deg for c in corrections]))))
    return 100.0 * (bias / step + heading * segment_m / (2.0 * step))
