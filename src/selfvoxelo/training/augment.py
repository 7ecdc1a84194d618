"""Training augmentation: one random rotation about z applied to both sweeps of a pair (the pair's
motion stays a rigid motion, conjugated by that rotation), an optional extra yaw of the current
sweep alone, random point dropout per sweep, and pairs fed in reverse order.

Why the extra yaw (off by default): a town is driven mostly straight, so most pairs hold almost
no yaw. Turning the current sweep about the sensor's z axis is exact (it is the sweep the sensor
would see had it yawed that much more), and the pair's motion becomes Rz(d) R, Rz(d) t, which the
self-supervised losses find unaided. Measured, it did not raise the flow fit's yaw (0.41 of the
truth, as without): what the net lacked was sideways flow, which a wide common rotation
(`max_yaw_deg`) teaches, with a yaw bias of its own (README, training benchmark).

Why reverse: a car drives forwards, so every pair of a drive moves the same way, and a network can
lower its loss by learning the usual speed of a kind of street instead of comparing the sweeps
(measured: a net trained without it predicted 0.4 m forward for a sweep paired with itself). The
self-supervised losses need no change: the reversed pair's motion is the inverse.
"""

from __future__ import annotations

import numpy as np


def rotate_about_z(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = points.copy()
    out[:, 0] = c * points[:, 0] - s * points[:, 1]
    out[:, 1] = s * points[:, 0] + c * points[:, 1]
    return out


def augment_pair(prev: np.ndarray, curr: np.ndarray, rng: np.random.Generator, max_yaw_deg: float,
                 dropout: float, reverse: float = 0.0, relative_yaw_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    angle = np.radians(rng.uniform(-max_yaw_deg, max_yaw_deg)) if max_yaw_deg > 0 else 0.0
    extra = np.radians(rng.uniform(-relative_yaw_deg, relative_yaw_deg)) if relative_yaw_deg > 0 else 0.0
    if angle or extra:  # rotations about z commute: the extra yaw adds to the common one
        prev, curr = rotate_about_z(prev, angle), rotate_about_z(curr, angle + extra)
    if dropout > 0:
        prev = prev[rng.random(len(prev)) >= dropout]
        curr = curr[rng.random(len(curr)) >= dropout]
    if reverse > 0 and rng.random() < reverse:
        prev, curr = curr, prev
    return prev, curr
