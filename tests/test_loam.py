"""LOAM (`loam`, `loam+mapping`): rings, features, known motions, degenerate sweeps, typed options."""

import logging

import numpy as np
import pytest
from conftest import is_real
from test_odometry import FakeSequence, per_frame_errors

from selfvoxelo.datasets import open_dataset
from selfvoxelo.errors import ConfigError
from selfvoxelo.hdl64 import ELEVATIONS_DEG, LASER_OFFSETS_M, lasers_by_elevation
from selfvoxelo.odometry import OdometryPipeline, make_method
from selfvoxelo.odometry.loam_features import FeatureSettings, extract_features, rings_by_order


def test_rings_from_the_order_and_from_the_elevation_agree_on_a_simulated_sweep(sim_root):
    """The simulator writes its 64 lasers one after another, as KITTI's files do, each leaving the
    head 0.1-0.2 m above the axis, with per-laser elevation errors of 0.03 deg against a spacing
    of 0.33-0.5 deg: the order and the elevation from each laser's start find the same rings (a
    sweep at standstill: the motion within a compensated sweep moves near points between rings).
    A laser whose first return lies just past the back of the car counts as two runs of the order
    (harmless: a ring's neighbours are found within 2.5 rings)."""
    sweep = open_dataset(sim_root, "00")[0][:, :3]
    by_order, by_elevation = rings_by_order(sweep), lasers_by_elevation(sweep)
    assert len(ELEVATIONS_DEG) <= by_order.max() + 1 <= len(ELEVATIONS_DEG) + 2
    for ring in np.unique(by_order):
        lasers = by_elevation[by_order == ring]
        assert np.mean(lasers == np.bincount(lasers).argmax()) > 0.98, ring


def test_the_laser_of_a_point_from_where_its_beam_starts(rng):
    """Points cast 2-60 m out from each laser's start, its offset along the normal of its beam:
    the laser read from elevation and range is the one that cast them. The nearest nominal
    elevation alone misplaces the near ones."""
    laser = np.repeat(np.arange(64), 200)
    theta, azimuth = np.radians(ELEVATIONS_DEG[laser]), rng.uniform(-np.pi, np.pi, len(laser))
    reach, h = rng.uniform(2.0, 60.0, len(laser)), LASER_OFFSETS_M[laser]
    beam = np.stack([np.cos(theta) * np.cos(azimuth), np.cos(theta) * np.sin(azimuth), np.sin(theta)], 1)
    normal = np.stack([-np.sin(theta) * np.cos(azimuth), -np.sin(theta) * np.sin(azimuth), np.cos(theta)], 1)
    points = h[:, None] * normal + reach[:, None] * beam
    assert np.array_equal(lasers_by_elevation(points), laser)
    elevation = np.degrees(np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1])))
    nominal = np.argmin(np.abs(elevation[:, None] - ELEVATIONS_DEG[None, :]), axis=1)
    assert np.mean(nominal[reach < 10] != laser[reach < 10]) > 0.5


def corner_ring(points_per_wall: int = 200) -> np.ndarray:
    """One ring across two walls that meet in a corner at (5, 5): x = 5 for y < 5, y = 5 for x < 5,
    in increasing azimuth, as a laser sees them."""
    y = np.linspace(-3.0, 5.0, points_per_wall, endpoint=False)
    x = np.linspace(5.0, -3.0, points_per_wall)
    wall = np.concatenate([np.stack([np.full_like(y, 5.0), y], 1), np.stack([x, np.full_like(x, 5.0)], 1)])
    return np.column_stack([wall, np.full(len(wall), -1.0)])


def test_the_corner_of_two_walls_is_an_edge_and_the_walls_are_planar():
    ring = corner_ring()
    features = extract_features(ring, FeatureSettings(sectors=1, edges_per_sector=1, planes_per_sector=4))
    assert len(features.edges) == 1 and np.allclose(features.edges[0, :2], [5.0, 5.0], atol=0.05)
    assert len(features.planes) == 4
    on_a_wall = np.isclose(features.planes[:, 0], 5.0) | np.isclose(features.planes[:, 1], 5.0)
    far_from_the_corner = np.linalg.norm(features.planes[:, :2] - [5.0, 5.0], axis=1) > 0.2
    assert np.all(on_a_wall & far_from_the_corner)


@pytest.mark.parametrize("method, bound_m, sim_bound_m", [("loam", 0.025, 0.025), ("loam+mapping", 0.04, 0.06)])
def test_loam_recovers_each_step_of_07(kitti_sweeps, method, bound_m, sim_bound_m):
    """From standstill, steps of 0.09-0.14 m: LOAM within 2.5 cm and 0.1 deg a frame of 07's
    ground truth (1.9 cm at most, measured: its point-to-line matches on foliage pull a step
    short, as the paper's 4.39 % for LOAM without mapping shows). With its mapping stage 4 cm on
    real 07, 6 cm on the simulated sample (4.6 measured; 0.9-7.6 cm on six simulated drives of the
    kind): on five sweeps the map is a few sweeps on 0.4 and 0.8 m voxels. A method that held the
    identity would be off by the whole step."""
    result = OdometryPipeline(open_dataset(kitti_sweeps, "07"), make_method(method), progress=False).run()
    t_err, r_err = per_frame_errors(result)
    assert np.all(t_err < (bound_m if is_real(kitti_sweeps) else sim_bound_m)) and np.all(r_err < 0.1), (t_err, r_err)
    assert not result.fallbacks


def open_ground(height_m: float = 1.73) -> np.ndarray:
    """A sweep of flat open ground: each downward HDL-64E laser draws a circle on it, in the
    order of the lasers and of the azimuth, as KITTI's files hold them."""
    rings = []
    for elevation in np.radians(ELEVATIONS_DEG[ELEVATIONS_DEG < -1.5]):
        radius = height_m / np.tan(-elevation)
        azimuth = np.linspace(-np.pi, np.pi, 2000, endpoint=False)
        rings.append(np.column_stack([radius * np.cos(azimuth), radius * np.sin(azimuth), np.full(2000, -height_m)]))
    xyz = np.concatenate(rings)
    return np.column_stack([xyz, np.zeros(len(xyz))]).astype(np.float32)


def test_a_sweep_without_edges_is_one_fallback(kitti_sweeps, caplog):
    """Open flat ground has planar points and no edges: LOAM cannot register it, says so once,
    and registers the sweep after it from the sweep before."""
    real = open_dataset(kitti_sweeps, "07")
    sweeps = [real[i] for i in range(4)]
    sweeps[2] = open_ground()
    assert len(extract_features(sweeps[2], FeatureSettings()).edges) == 0
    with caplog.at_level(logging.WARNING, logger="selfvoxelo"):
        result = OdometryPipeline(FakeSequence(sweeps), make_method("loam"), progress=False).run()
    assert [f for f, _ in result.fallbacks] == [2]
    assert "only 0 edge and" in caplog.text and "planar points (need 10 and 50)" in caplog.text


def test_loam_options_are_typed():
    with pytest.raises(ConfigError, match="method loam: option rings: Input should be 'order' or 'elevation'"):
        make_method("loam", {"rings": "ring-index"})
    with pytest.raises(ConfigError, match="method loam\\+mapping: unknown option 'map_voxel_m'"):
        make_method("loam+mapping", {"map_voxel_m": 1.0})
    mapping = make_method("loam+mapping", {"init": "identity", "map_radius_m": 50})
    assert mapping.odometry.options.init == "identity" and mapping.options.map_radius_m == 50.0
