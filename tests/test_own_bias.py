"""The net's own yaw (training/own_bias.py): measured by mirror symmetry, taken off at inference."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from selfvoxelo.config import load_config
from selfvoxelo.geometry import so3_exp, yaw_deg
from selfvoxelo.model.checkpoint import build_model
from selfvoxelo.training.own_bias import own_yaw_deg
from selfvoxelo.training.pairs import SweepPairs


class KabschNet:
    """Reads a pair's motion exactly from point correspondences (the sweeps hold the same points in
    the same order), then turns it by `own_deg` about z whatever the scene: a net with a known own yaw."""

    def __init__(self, own_deg: float):
        self.own = so3_exp(np.array([0.0, 0.0, np.radians(own_deg)]))

    def encode_points(self, points):
        return points[:, :3].astype(np.float64), None

    def refined_motion(self, _points_prev, a, b, _voxels, own_bias=True):
        ca, cb = a - a.mean(0), b - b.mean(0)
        U, _, Vt = np.linalg.svd(ca.T @ cb)
        R = Vt.T @ np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
        return self.own @ R, b.mean(0) - R @ a.mean(0)


def drive(frames: int, seed: int) -> list[np.ndarray]:
    """Sweeps of one rigid asymmetric scene (more structure left of the car than right) seen from a
    car that turns by a different yaw each frame."""
    rng = np.random.default_rng(seed)
    scene = rng.normal(size=(400, 4)) * [20, 8, 2, 1] + [0, 6, 0, 0]
    sweeps, R, t = [], np.eye(3), np.zeros(3)
    for _ in range(frames):
        sweep = scene.copy()
        sweep[:, :3] = scene[:, :3] @ R.T + t
        sweeps.append(sweep.astype(np.float32))
        R = so3_exp(np.array([0.0, 0.0, np.radians(rng.uniform(-3, 3))])) @ R
        t = t + [1.0, 0.0, 0.0]
    return sweeps


@pytest.mark.parametrize("own_deg, plane_y", [(0.0, 0.0), (0.12, 0.0), (-0.4, 0.0), (0.12, 0.1), (-0.4, -3.0)])
def test_the_measured_own_yaw_is_the_yaw_a_net_adds_whatever_the_scene(own_deg, plane_y):
    pairs = SweepPairs([drive(12, 1), drive(9, 2)])
    mean, error = own_yaw_deg(KabschNet(own_deg), pairs, count=10, plane_y=plane_y)
    # the scenes turn by up to 3 deg a frame and are not their own mirror image, yet only the added yaw is left
    assert mean == pytest.approx(own_deg, abs=1e-6) and error < 1e-6
    turns = [
        yaw_deg(KabschNet(0.0).refined_motion(None, a[:, :3], b[:, :3], None)[0])
        for a, b in (pairs[k] for k in range(5))
    ]
    assert max(abs(x) for x in turns) > 0.5


@pytest.mark.parametrize("passes", [1, 2])
def test_the_stored_own_yaw_is_taken_off_the_whole_reading_once(sim_root, passes):
    from selfvoxelo.datasets import open_dataset

    config = load_config("small")
    config = config.model_copy(
        update={
            "model": config.model.model_copy(
                update={"refine_passes": passes, "mirror_average": False, "reverse_average": False}
            )
        }
    )
    torch.manual_seed(0)
    net = build_model(config).eval()
    sweeps = open_dataset(sim_root, "00")
    R0, t0 = net.predict_motion(sweeps[0], sweeps[1])
    net.config = config.model_copy(update={"model": config.model.model_copy(update={"own_yaw_bias_deg": 0.25})})
    R1, t1 = net.predict_motion(sweeps[0], sweeps[1])
    # once, after the passes: a second pass neither sees the correction nor adds its own
    assert yaw_deg(R1) == pytest.approx(yaw_deg(R0) - 0.25, abs=1e-9)
    np.testing.assert_allclose(t1, t0)
    bev0, _ = net.encode_points(sweeps[0])
    bev1, voxels1 = net.encode_points(sweeps[1])
    np.testing.assert_allclose(net.refined_motion(sweeps[0], bev0, bev1, voxels1, own_bias=False)[0], R0, atol=1e-12)
    # read mirrored or backwards too, the own yaw cancels in the reading, so none is taken off
    for switch in ("mirror_average", "reverse_average"):
        readings = []
        for yaw in (0.0, 0.25):
            net.config = config.model_copy(
                update={"model": config.model.model_copy(update={switch: True, "own_yaw_bias_deg": yaw})}
            )
            readings.append(net.predict_motion(sweeps[0], sweeps[1])[0])
        np.testing.assert_allclose(readings[1], readings[0], atol=1e-12)
        assert abs(yaw_deg(readings[0]) - yaw_deg(R0)) > 1e-6  # and it is another reading


def test_the_mirror_about_a_plane_keeps_the_plane_and_swaps_its_sides():
    from selfvoxelo.geometry import mirror_y

    points = np.array([[1.0, 0.1, 2.0, 0.5], [3.0, 0.6, -1.0, 0.2], [0.0, -0.4, 0.0, 0.9]], dtype=np.float32)
    mirrored = mirror_y(points, plane_y=0.1)
    np.testing.assert_allclose(mirrored[:, 1], [0.1, -0.4, 0.6], atol=1e-6)
    np.testing.assert_array_equal(mirrored[:, [0, 2, 3]], points[:, [0, 2, 3]])
    np.testing.assert_allclose(mirror_y(mirrored, plane_y=0.1), points, atol=1e-6)
