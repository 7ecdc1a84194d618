"""The KITTI odometry metric, as the official devkit's `evaluate_odometry.cpp` computes it.

For every first frame (one in ten) and every length L in 100, 200, ..., 800 m, the segment ends at
the first frame whose ground-truth path length exceeds that of the first frame plus L (segments
that run past the end are skipped). With E = inv(inv(P_i) P_j) inv(Q_i) Q_j (P estimate, Q ground
truth), t_err = |t(E)| / L and r_err = acos(clamp((tr R(E) - 1) / 2)) / L. A sequence's figure is
the mean over its segments; a pooled figure is the mean over every segment of every sequence.

The devkit accumulates the path length in single precision (`vector<float>`), and so do we, so
segment ends fall on the same frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SelfVoxeLOError

SEGMENT_LENGTHS = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
STEP_SIZE = 10  # first frames: one every ten (one a second at 10 Hz)


@dataclass
class SegmentErrors:
    """Per-segment errors of one sequence: t_err in m/m, r_err in rad/m."""

    first_frame: np.ndarray
    length: np.ndarray
    t_err: np.ndarray
    r_err: np.ndarray

    def __len__(self) -> int:
        return len(self.t_err)

    @staticmethod
    def concatenate(parts: list[SegmentErrors]) -> SegmentErrors:
        return SegmentErrors(
            *(
                np.concatenate([getattr(p, f) for p in parts]) if parts else np.zeros(0)
                for f in ("first_frame", "length", "t_err", "r_err")
            )
        )

    def summary(self) -> dict:
        """t_rel in %, r_rel in deg/100 m, and the segment count (NaN figures when no segment fits)."""
        n = len(self)
        return {
            "t_rel": float(np.mean(self.t_err) * 100.0) if n else float("nan"),
            "r_rel": float(np.degrees(np.mean(self.r_err)) * 100.0) if n else float("nan"),
            "segments": int(n),
        }

    def by_length(self) -> dict[float, dict]:
        """Mean errors per segment length (the paper's Fig. 3b), same units as `summary`."""
        out = {}
        for L in SEGMENT_LENGTHS:
            mask = self.length == L
            if mask.any():
                out[L] = {
                    "t_rel": float(self.t_err[mask].mean() * 100.0),
                    "r_rel": float(np.degrees(self.r_err[mask].mean()) * 100.0),
                    "segments": int(mask.sum()),
                }
        return out


def trajectory_distances(poses: np.ndarray) -> np.ndarray:
    """Cumulative path length of the ground truth, accumulated in float32 like the devkit."""
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    dist = np.empty(len(poses), dtype=np.float32)
    dist[0] = 0.0
    running = np.float32(0.0)
    for i, step in enumerate(steps.tolist(), start=1):
        running = np.float32(float(running) + step)  # float + double, stored as float
        dist[i] = running
    return dist


def check_trajectories(gt: np.ndarray, est: np.ndarray, name: str = "") -> None:
    where = f"sequence {name}: " if name else ""
    if len(est) != len(gt):
        raise SelfVoxeLOError(f"{where}the estimate has {len(est)} poses but the ground truth has {len(gt)}")
    for label, poses in (("estimate", est), ("ground truth", gt)):
        if not np.all(np.isfinite(poses)):
            raise SelfVoxeLOError(f"{where}the {label} holds NaN or inf")


def segment_errors(gt: np.ndarray, est: np.ndarray, lengths=SEGMENT_LENGTHS, step: int = STEP_SIZE) -> SegmentErrors:
    """Every devkit segment of one sequence. `gt` and `est` are [N, 4, 4] in the same frame."""
    gt = np.asarray(gt, dtype=np.float64)
    est = np.asarray(est, dtype=np.float64)
    check_trajectories(gt, est)
    dist = trajectory_distances(gt)
    firsts = np.arange(0, len(gt), step)
    lengths = np.asarray(lengths, dtype=np.float32)
    # Threshold dist[first] + len in float32, first frame with dist > threshold (dist is non-decreasing).
    thresholds = dist[firsts][:, None] + lengths[None, :]
    lasts = np.searchsorted(dist, thresholds, side="right")
    valid = lasts < len(gt)
    first_idx = np.broadcast_to(firsts[:, None], lasts.shape)[valid]
    last_idx = lasts[valid]
    seg_len = np.broadcast_to(lengths[None, :], lasts.shape)[valid].astype(np.float64)

    # A general matrix inverse, as the devkit's Matrix::inv: pose files hold 6-7 digits, so their
    # rotations are not exactly orthonormal and the transpose would shift r_rel in the 4th decimal.
    delta_gt = np.linalg.inv(gt[first_idx]) @ gt[last_idx]
    delta_est = np.linalg.inv(est[first_idx]) @ est[last_idx]
    error = np.linalg.inv(delta_est) @ delta_gt
    # The devkit reads the diagonal into floats, sums them in float and stores the cosine in a
    # float before acos. That rounding quantises small rotation errors (steps of about 3e-4 rad)
    # and its published figures carry it, so we round the same way.
    diag = np.diagonal(error[:, :3, :3], axis1=1, axis2=2).astype(np.float32)
    trace = (diag[:, 0] + diag[:, 1]) + diag[:, 2]
    cos = np.clip((0.5 * (trace.astype(np.float64) - 1.0)).astype(np.float32), -1.0, 1.0)
    r_err = np.arccos(cos).astype(np.float64)
    t_err = np.linalg.norm(error[:, :3, 3], axis=1)
    return SegmentErrors(first_idx.astype(np.int64), seg_len, t_err / seg_len, r_err / seg_len)
