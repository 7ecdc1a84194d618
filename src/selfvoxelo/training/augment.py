"""Training augmentation: one random rotation about z applied to both sweeps of a pair (the pair's
motion stays a rigid motion, conjugated by that rotation), an optional horizontal shift of the
current sweep alone, an optional mirror of the pair, random point dropout per sweep, and pairs fed
in reverse order. None of the last four is in the paper; why each is here (docs/findings.md):

- the shift: a car never moves sideways, so flow heads never learn to see sideways flow, and a
  rigid fit to their flows then finds little of a yaw. The moved sweep is that of a sensor moved
  by `relative_shift_m`, its motion R, t + d.
- the mirror: a town driven on the right is not its own mirror image. Mirroring both sweeps
  (y -> -y) gives the pair of the mirrored town, motion S R S, S t: a left turn for a right one.
- reverse: every pair of a drive moves forwards, and a net can learn a street's usual speed
  instead of comparing the sweeps. The reversed pair's motion is the inverse; the losses need no change.

A teacher's motion of the pair (training/teacher.py) is carried through each of them.
"""

from __future__ import annotations

import numpy as np

from ..geometry import MIRROR_Y, inverse_pose, mirror_y


def rotate_about_z(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = points.copy()
    out[:, 0] = c * points[:, 0] - s * points[:, 1]
    out[:, 1] = s * points[:, 0] + c * points[:, 1]
    return out


def rotation_about_z(angle: float) -> np.ndarray:
    """The 4x4 pose of `rotate_about_z`: what conjugates a pair's motion."""
    c, s = np.cos(angle), np.sin(angle)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def augment_pair(
    prev: np.ndarray, curr: np.ndarray, rng: np.random.Generator, cfg, motion: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The augmented pair and its motion (4x4, x_curr = M x_prev; None stays None); `cfg` is the
    train section (TrainConfig). An augmentation that is off draws nothing, so adding one leaves
    the random stream of configs without it unchanged."""

    def uniform(bound: float) -> float:
        return rng.uniform(-bound, bound) if bound > 0 else 0.0

    angle = np.radians(uniform(cfg.max_yaw_deg))
    shift = [uniform(bound) for bound in cfg.relative_shift_m]
    mirrored = cfg.mirror_pairs > 0 and rng.random() < cfg.mirror_pairs
    M = None if motion is None else np.asarray(motion, dtype=np.float64)
    if angle:
        prev, curr = rotate_about_z(prev, angle), rotate_about_z(curr, angle)
        M = None if M is None else rotation_about_z(angle) @ M @ rotation_about_z(-angle)
    if any(shift):
        curr = curr.copy()
        curr[:, :2] += np.asarray(shift, dtype=curr.dtype)
        if M is not None:
            M = M.copy()
            M[:2, 3] += shift
    if mirrored:
        prev, curr = mirror_y(prev), mirror_y(curr)
        M = None if M is None else MIRROR_Y @ M @ MIRROR_Y
    if cfg.point_dropout > 0:
        prev = prev[rng.random(len(prev)) >= cfg.point_dropout]
        curr = curr[rng.random(len(curr)) >= cfg.point_dropout]
    if cfg.reverse_pairs > 0 and rng.random() < cfg.reverse_pairs:
        prev, curr = curr, prev
        M = None if M is None else inverse_pose(M)
    return prev, curr, M
