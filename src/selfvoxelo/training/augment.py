"""Training augmentation: one random rotation about z applied to both sweeps of a pair (the pair's
motion stays a rigid motion, conjugated by that rotation), an optional extra yaw and horizontal
shift of the current sweep alone, an optional mirror of the pair, random point dropout per sweep,
and pairs fed in reverse order.

Why the extra yaw (off by default): a town is driven mostly straight, so most pairs hold almost
no yaw. Turning the current sweep about the sensor's z axis is exact (it is the sweep the sensor
would see had it yawed that much more), and the pair's motion becomes Rz(d) R, Rz(d) t, which the
self-supervised losses find unaided. Measured, it did not raise the flow fit's yaw (0.41 of the
truth, as without): what the net lacked was sideways flow, which a wide common rotation
(`max_yaw_deg`) teaches, with a yaw bias of its own (docs/training_experiments.md).

Why the shift (off by default): the same lack, taught where it is missing. A car never moves
sideways, so the flow heads never learn to see a sideways displacement, and a yaw is then seen only
in the forward flow of the cells beside the car (a rigid fit to such flows finds about 0.4 of the
yaw). Moving the current sweep by up to `relative_shift_m` (x, y) asks for sideways flow at
every cell, in the world's usual orientation (along x, the way the car drives, the speeds already
vary). It is the sweep of a sensor moved by that much, except that the rays of the moved sweep
start off its origin (small against 0.5-1 m shifts beside ranges of 5-70 m); the motion becomes
R, t + d.

Why the mirror (off by default): a town driven on the right is not its own mirror image, and a net
can read a turn's direction from the side the kerb is on. Mirroring both sweeps (y -> -y) is a
reflection S of the pair, its motion S R S, S t: the pair of the mirrored town, a left turn for a
right one.

Why reverse: a car drives forwards, so every pair of a drive moves the same way, and a network can
lower its loss by learning the usual speed of a kind of street instead of comparing the sweeps
(measured: a net trained without it predicted 0.4 m forward for a sweep paired with itself). The
self-supervised losses need no change: the reversed pair's motion is the inverse.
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

    angle, extra = np.radians(uniform(cfg.max_yaw_deg)), np.radians(uniform(cfg.relative_yaw_deg))
    shift = [uniform(bound) for bound in cfg.relative_shift_m]
    mirrored = cfg.mirror_pairs > 0 and rng.random() < cfg.mirror_pairs
    if angle or extra:  # rotations about z commute: the extra yaw adds to the common one
        prev, curr = rotate_about_z(prev, angle), rotate_about_z(curr, angle + extra)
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
