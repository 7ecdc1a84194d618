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
"""

from __future__ import annotations

import numpy as np

from ..geometry import mirror_y


def rotate_about_z(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = points.copy()
    out[:, 0] = c * points[:, 0] - s * points[:, 1]
    out[:, 1] = s * points[:, 0] + c * points[:, 1]
    return out


def augment_pair(prev: np.ndarray, curr: np.ndarray, rng: np.random.Generator, cfg) -> tuple[np.ndarray, np.ndarray]:
    """The augmented pair; `cfg` is the train section (TrainConfig). An augmentation that is off
    draws nothing, so adding one leaves the random stream of configs without it unchanged."""

    def uniform(bound: float) -> float:
        return rng.uniform(-bound, bound) if bound > 0 else 0.0

    angle = np.radians(uniform(cfg.max_yaw_deg))
    shift = [uniform(bound) for bound in cfg.relative_shift_m]
    mirrored = cfg.mirror_pairs > 0 and rng.random() < cfg.mirror_pairs
    if angle:
        prev, curr = rotate_about_z(prev, angle), rotate_about_z(curr, angle)
    if any(shift):
        curr = curr.copy()
        curr[:, :2] += np.asarray(shift, dtype=curr.dtype)
    if mirrored:
        prev, curr = mirror_y(prev), mirror_y(curr)
    if cfg.point_dropout > 0:
        prev = prev[rng.random(len(prev)) >= cfg.point_dropout]
        curr = curr[rng.random(len(curr)) >= cfg.point_dropout]
    if cfg.reverse_pairs > 0 and rng.random() < cfg.reverse_pairs:
        prev, curr = curr, prev
    return prev, curr
