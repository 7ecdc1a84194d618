"""NDT-P2D (`ndt`): its score's derivatives, known motions, degenerate sweeps and typed options."""

import logging

import numpy as np
import pytest
from conftest import is_real
from test_odometry import FakeSequence, metre_patch, per_frame_errors

from selfvoxelo.datasets import open_dataset
from selfvoxelo.errors import ConfigError
from selfvoxelo.geometry import apply_step
from selfvoxelo.odometry import OdometryPipeline, make_method
from selfvoxelo.odometry.ndt import NdtAligner, NdtGrid, score_constants


def test_the_newton_step_has_the_scores_own_gradient_and_hessian(rng):
    """The analytic gradient and Hessian agree with central differences of the score, on a grid
    whose one voxel holds every point (so no point changes voxel within the differences)."""
    cloud = rng.normal(size=(4000, 3)) * [4.0, 2.0, 0.5] + 25.0
    aligner = NdtAligner(NdtGrid.build(cloud, 50.0, 6, 0.01), outlier_share=0.55)
    source = cloud[:600] + rng.normal(scale=0.5, size=(600, 3))
    pose = apply_step(np.eye(4), np.array([0.1, -0.05, 0.02, 0.01, -0.02, 0.03]))
    _, gradient, hessian, matched = aligner.newton_step(source, pose)
    assert matched == 600

    def cost(step):
        return aligner.cost(source, apply_step(pose, step))

    h, eye = 1e-3, np.eye(6)
    numeric_gradient = np.array([(cost(h * e) - cost(-h * e)) / (2 * h) for e in eye])
    numeric_hessian = np.array(
        [
            [
                (cost(h * (a + b)) - cost(h * (a - b)) - cost(h * (b - a)) + cost(-h * (a + b))) / (4 * h * h)
                for b in eye
            ]
            for a in eye
        ]
    )
    assert np.abs(numeric_gradient - gradient).max() < 1e-3 * np.abs(gradient).max()
    assert np.abs(numeric_hessian - hessian).max() < 1e-3 * np.abs(hessian).max()


def test_the_score_constants_are_magnussons():
    """Eq. 6.8 for 1 m voxels and a 0.55 outlier share: d1 = -2.217, d2 = 0.433 (as PCL computes them)."""
    d1, d2 = score_constants(1.0, 0.55)
    assert d1 == pytest.approx(-2.2170, abs=1e-3) and d2 == pytest.approx(0.4326, abs=1e-3)


def test_ndt_recovers_each_step_of_07_and_00(kitti_sweeps):
    """Scan to scan from the identity: within 2 cm and 0.1 deg a frame of 07's ground truth (steps
    of 0.09-0.17 m; a grid that held the identity would be off by the whole step). On the
    simulated 00 (steps of 0.6-0.75 m) within 5 cm; real 00's ground truth is loose (5-18 cm),
    so there the steps' length is checked instead."""
    result = OdometryPipeline(open_dataset(kitti_sweeps, "07"), make_method("ndt"), progress=False).run()
    t_err, r_err = per_frame_errors(result)
    assert np.all(t_err < 0.02) and np.all(r_err < 0.1), (t_err, r_err)
    assert not result.fallbacks
    result = OdometryPipeline(open_dataset(kitti_sweeps, "00"), make_method("ndt"), progress=False).run()
    if is_real(kitti_sweeps):
        steps = np.linalg.norm(np.diff(result.poses[:, :3, 3], axis=0), axis=1)
        assert np.all((steps > 0.65) & (steps < 0.9)), steps
    else:
        t_err, _ = per_frame_errors(result)
        assert np.all(t_err < 0.05), t_err


def test_a_sweep_with_too_few_gaussians_is_one_fallback(kitti_sweeps, caplog):
    """500 points in a 1 m patch pass the pipeline's floor but fill one or two voxels: unusable."""
    real = open_dataset(kitti_sweeps, "07")
    sweeps = [real[i] for i in range(4)]
    sweeps[2] = metre_patch(sweeps[2])
    with caplog.at_level(logging.WARNING, logger="selfvoxelo"):
        result = OdometryPipeline(FakeSequence(sweeps), make_method("ndt"), progress=False).run()
    assert [f for f, _ in result.fallbacks] == [2]
    assert "points after 0.5 m downsampling" in caplog.text or "voxels of 1.0 m" in caplog.text


def test_ndt_options_are_typed():
    with pytest.raises(ConfigError, match="method ndt: option voxels_m.0: Input should be greater than 0"):
        make_method("ndt", {"voxels_m": [0.0]})
    with pytest.raises(ConfigError, match="method ndt: option voxels_m: .*at least 1 item"):
        make_method("ndt", {"voxels_m": []})
    assert make_method("ndt", {"voxels_m": [2, 1]}).resolved_options()["voxels_m"] == [2.0, 1.0]
