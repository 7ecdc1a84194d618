"""The network's own yaw: the part of its reading that does not mirror with the scene, measured on
the training pairs at the end of training, through the passes odometry makes, and taken off its
motion at inference (`model.own_yaw_bias_deg`; not in the paper). No ground truth is read.

Why: mirroring a pair (y -> -y on both sweeps; the grid is symmetric about y = 0, so the voxels
mirror exactly) mirrors its motion, so the yaw of a net that reads only the scene changes sign
with it, and half the sum of the two readings is zero. What is left is a yaw the net adds whatever
it sees. Training mirrors half its pairs, but that does not remove such a yaw: it is as wrong on a
mirrored pair as on any other, and the losses weigh a tenth of a degree at almost nothing (in L_tr's
|R* - R|_F^2 it is 3e-6). Measured on the training benchmark (docs/training_experiments.md): one
30-minute net added -0.08 to -0.14 deg a frame on all five towns, trained on or not, and taking
off what this module measured took its t_rel on the test town from 25.4 to 19.8 %, and the next
run's from 22.8 to 12.5 %. Where a net's own yaw is small beside the part the scene causes
(which differs by town), taking it off is a coin toss: over nine nets and towns, 5 better.

Not the grid's doing: y = 0 is a cell boundary, so the mirror about it takes even rows to odd ones,
and the stride-2 convolutions, which centre their cells on even rows, see a mirrored scene on
another sub-grid. A mirror about y = half a cell takes every such sub-grid onto itself, yet
measured the same own yaw (the 12.5 % net, one pass, on its training towns: -0.081 +- 0.009 deg a
frame against -0.075 +- 0.010; `scripts/measure_own_yaw.py --plane-y 0.1 --print-only`). The yaw
is in the weights.

Only the yaw: the sideways translation's own part, measured the same way, did not carry over from
the training towns to the test town in the nets we measured, so it is left alone.
"""

from __future__ import annotations

import numpy as np
import torch
from tqdm import tqdm

from ..geometry import mirror_y, yaw_deg
from ..model.network import SelfVoxeLONet
from .pairs import SweepPairs


@torch.no_grad()
def own_yaw_deg(
    net: SelfVoxeLONet, pairs: SweepPairs, count: int, progress: bool = False, plane_y: float = 0.0
) -> tuple[float, float]:
    """(mean, standard error) in degrees of half the sum of the yaw read on a pair and on its mirror
    image about the plane y = `plane_y` (a mirror about any such plane turns the other way by the
    same yaw), over `count` consecutive pairs evenly spaced over `pairs` (one reading each, without
    the stored own yaw taken off). Call eval() on `net` first."""
    consecutive = np.flatnonzero(pairs.index[:, 2] - pairs.index[:, 1] == 1)
    if len(consecutive) == 0:
        raise ValueError("no consecutive pairs to measure the own yaw on")
    chosen = consecutive[np.linspace(0, len(consecutive) - 1, min(count, len(consecutive))).round().astype(int)]
    halves = []
    for k in tqdm(chosen, desc="own yaw, pairs as they are and mirrored", unit="pair", disable=not progress):
        prev, curr = pairs[int(k)]
        readings = []
        for a, b in ((prev, curr), (mirror_y(prev, plane_y), mirror_y(curr, plane_y))):
            bev_a, _ = net.encode_points(a)
            bev_b, voxels_b = net.encode_points(b)
            R, _ = net.refined_motion(a, bev_a, bev_b, voxels_b, own_bias=False)
            readings.append(yaw_deg(R))
        halves.append(sum(readings) / 2)
    halves = np.array(halves)
    return float(halves.mean()), float(halves.std() / np.sqrt(len(halves)))
