"""Range image, normals and voxel averaging, against analytic planes, scipy PCA normals on real
KITTI sweeps, and a NumPy reference of the voxel means."""

import math

import numpy as np
import pytest
import torch
from conftest import is_real
from scipy.spatial import cKDTree

from selfvoxelo.config import PreprocessConfig
from selfvoxelo.datasets import open_dataset
from selfvoxelo.preprocess import grid_of, point_normals, preprocess_sweep, project, voxelize

CFG = PreprocessConfig()


def lidar_scan_of_planes(rows=48, cols=900, noise=0.0, rng=None):
    """A spinning LiDAR at the origin seeing the ground z = -1.7 and a wall x = 12 (ahead)."""
    elevation = np.radians(np.linspace(2.0, -24.0, rows))
    azimuth = np.linspace(-np.pi, np.pi, cols, endpoint=False)
    el, az = np.meshgrid(elevation, azimuth, indexing="ij")
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1).reshape(-1, 3)
    t_ground = np.where(d[:, 2] < -1e-3, -1.7 / np.minimum(d[:, 2], -1e-3), np.inf)
    t_wall = np.where(d[:, 0] > 1e-3, 12.0 / np.maximum(d[:, 0], 1e-3), np.inf)
    t = np.minimum(t_ground, t_wall)
    keep = np.isfinite(t) & (t < 60)
    points = d[keep] * t[keep, None]
    if noise:
        points += rng.normal(scale=noise, size=points.shape)
    truth = np.where((t_wall < t_ground)[keep, None], [-1.0, 0, 0], [0, 0, 1.0])  # facing the sensor
    return torch.from_numpy(points.astype(np.float32)), truth


def test_rows_follow_elevation_and_the_nearest_point_owns_a_pixel():
    # two points on one ray (same pixel) and one just below the field of view
    xyz = torch.tensor([[10.0, 0.0, 0.0], [5.0, 0.0, 0.0], [10.0, 0.0, -10.0]])
    image = project(xyz, 64, 1024, 3.0, -25.0)
    expected_row = math.floor(3.0 / (28.0 / 64))  # elevation 0 lies 3 deg below the top
    assert image.row[0] == image.row[1] == expected_row
    assert image.row[2] == 63  # -45 deg is clamped into the last row
    assert image.col[0] == 512  # straight ahead is the centre column
    assert image.owner[image.pixel[0]] == 1  # the nearer point


def test_normals_of_analytic_planes_face_the_sensor():
    xyz, truth = lidar_scan_of_planes()
    cfg = PreprocessConfig(range_rows=48, range_cols=900, fov_up_deg=2.25, fov_down_deg=-24.25)
    normals = point_normals(xyz, cfg).numpy()
    valid = np.linalg.norm(normals, axis=1) > 0.5
    assert valid.mean() > 0.9
    cos = (normals[valid] * truth[valid]).sum(1)
    # points on the ground-wall edge mix the two planes; everything else is exact
    assert np.median(cos) > 0.9999 and (cos > 0.99).mean() > 0.97
    assert ((normals * xyz.numpy()).sum(1) <= 1e-6).all()


def test_normals_on_a_sweep_agree_with_pca_and_ground_points_up(kitti_sweeps):
    """Range-image normals face the sensor, point up on the ground around the car, and agree with
    PCA normals of planar neighbourhoods: median within 7 deg on real KITTI, and 7.5 on the
    simulated sample (7.0 when this bound was set)."""
    points = open_dataset(kitti_sweeps, "07")[0]
    normals = point_normals(torch.from_numpy(points[:, :3].copy()), CFG).numpy()
    assert ((normals * points[:, :3]).sum(1) <= 1e-4).all(), "normals must face the sensor"
    valid = np.linalg.norm(normals, axis=1) > 0.5
    assert valid.mean() > 0.9

    # ground right around the car (the sensor sits 1.73 m above it): normals close to +z
    horizontal = np.hypot(points[:, 0], points[:, 1])
    ground = valid & (horizontal > 4) & (horizontal < 12) & (np.abs(points[:, 2] + 1.73) < 0.15)
    assert ground.sum() > 5000
    assert np.median(normals[ground, 2]) > 0.99
    assert (normals[ground, 2] > math.cos(math.radians(15))).mean() > 0.8

    # PCA normals of planar neighbourhoods (scipy cKDTree, radius growing with range)
    tree = cKDTree(points[:, :3])
    rng = np.random.default_rng(0)
    sample = rng.choice(len(points), 3000, replace=False)
    ranges = np.linalg.norm(points[sample, :3], axis=1)
    errors = []
    for i, neighbours in zip(sample, tree.query_ball_point(points[sample, :3], np.maximum(0.3, 0.02 * ranges))):
        if len(neighbours) < 10 or not valid[i]:
            continue
        q = points[neighbours, :3] - points[neighbours, :3].mean(0)
        eigenvalues, eigenvectors = np.linalg.eigh(q.T @ q)
        if eigenvalues[0] < 0.02 * eigenvalues[1]:  # planar
            errors.append(np.degrees(np.arccos(min(1.0, abs(normals[i] @ eigenvectors[:, 0])))))
    assert len(errors) > 500
    assert np.median(errors) < (7.0 if is_real(kitti_sweeps) else 7.5) and np.percentile(errors, 80) < 15.0


def reference_voxels(points: np.ndarray, normals: np.ndarray, cfg: PreprocessConfig):
    """Voxel means in plain NumPy: np.unique over integer cells, sums with np.add.at. Cells are
    computed in float32 as the library does (float64 moves a few boundary points)."""
    origin, size = np.float32(cfg.extent_min), np.float32(cfg.voxel_size)
    cell = np.floor((points[:, :3] - origin) / size).astype(np.int64)
    nz, ny, nx = cfg.grid_shape
    inside = np.all((cell >= 0) & (cell < [nx, ny, nz]), axis=1)
    zyx = cell[inside][:, ::-1]
    feats = np.concatenate([points[inside, :3], normals[inside], points[inside, 3:]], 1).astype(np.float64)
    cells, inverse, counts = np.unique(zyx, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((len(cells), 7))
    np.add.at(sums, inverse.ravel(), feats)
    means = sums / counts[:, None]
    means[:, 3:6] /= np.maximum(np.linalg.norm(means[:, 3:6], axis=1, keepdims=True), 1e-12)
    return cells, means, counts


def test_voxel_means_equal_a_numpy_reference(kitti_sweeps):
    points = open_dataset(kitti_sweeps, "07")[2]
    cfg = PreprocessConfig(max_voxels=10**6)
    torch_points = torch.from_numpy(points.copy())
    normals = point_normals(torch_points[:, :3], cfg)
    voxels = voxelize(torch_points, normals, grid_of(cfg), cfg.max_voxels)
    cells, means, counts = reference_voxels(points, normals.numpy(), cfg)
    assert np.array_equal(voxels.coords.numpy(), cells)
    assert np.array_equal(voxels.counts.numpy(), counts)
    assert np.allclose(voxels.features.numpy(), means, atol=2e-5)
    assert voxels.counts.sum() == (voxels.point_voxel >= 0).sum()


def test_voxel_cap_keeps_the_nearest_voxels(kitti_sweeps):
    points = torch.from_numpy(open_dataset(kitti_sweeps, "07")[0].copy())
    full = preprocess_sweep(points, PreprocessConfig(max_voxels=10**6))
    capped = preprocess_sweep(points, PreprocessConfig(max_voxels=20000))
    assert full.coords.shape[0] > 40000 and capped.coords.shape[0] == 20000
    full_range = full.features[:, :3].norm(dim=1)
    kept = torch.isin(_keys(full.coords), _keys(capped.coords))
    assert full_range[kept].max() <= full_range[~kept].min()
    # the kept voxels are unchanged, and points of dropped voxels map to -1
    assert torch.allclose(full.features[kept], capped.features)
    assert torch.equal(capped.point_voxel >= 0, kept[full.point_voxel.clamp_min(0)] & (full.point_voxel >= 0))


def test_mirrored_voxels_are_the_voxels_of_the_mirrored_sweep(kitti_sweeps):
    """VoxelBatch.mirrored_y against voxelising the mirrored points with their mirrored normals:
    the same cells and means; mirrored twice, the batch itself; each sweep sorted by cell; and the
    one sweep `sweep` takes out of a batch is that sweep's voxels. Points within 1 mm of a cell
    border across y are left out: these sweeps' coordinates are rounded, so hundreds lie on one,
    where a point and its mirror image both go to the cell above."""
    from selfvoxelo.preprocess import VoxelBatch

    cfg, sequence = PreprocessConfig(max_voxels=10**6), open_dataset(kitti_sweeps, "07")
    sweeps = []
    for i in (0, 1):
        points = torch.from_numpy(sequence[i].copy())
        across = (points[:, 1] - cfg.extent_min[1]) / cfg.voxel_size[1]
        sweeps.append(points[(across - across.round()).abs() * cfg.voxel_size[1] > 1e-3])
    voxels = [voxelize(p, point_normals(p[:, :3], cfg), grid_of(cfg), cfg.max_voxels) for p in sweeps]
    batch = VoxelBatch.collate(voxels, grid_of(cfg))
    mirrored = batch.mirrored_y()
    twice = mirrored.mirrored_y()
    assert torch.equal(twice.coords, batch.coords) and torch.equal(twice.features, batch.features)
    for index, (points, own) in enumerate(zip(sweeps, voxels)):
        one = mirrored.sweep(index)
        keys = _keys(one.coords[:, 1:])
        assert one.batch_size == 1 and torch.all(keys[1:] > keys[:-1])
        assert torch.equal(batch.sweep(index).features, own.features)
        flip = torch.tensor([1.0, -1.0, 1.0])
        reference = voxelize(
            points * torch.tensor([1.0, -1.0, 1.0, 1.0]),
            point_normals(points[:, :3], cfg) * flip,
            grid_of(cfg),
            cfg.max_voxels,
        )
        ref_keys = _keys(reference.coords)
        assert torch.equal(keys, ref_keys) and torch.equal(one.counts, reference.counts) and len(keys) > 40000
        assert torch.allclose(one.features, reference.features, atol=1e-5)


def _keys(coords: torch.Tensor) -> torch.Tensor:
    c = coords.long()
    return (c[:, 0] * 10_000 + c[:, 1]) * 10_000 + c[:, 2]


def test_points_outside_the_grid_are_dropped():
    points = torch.tensor([[1.0, 1.0, 0.0, 0.5], [100.0, 0.0, 0.0, 0.1], [1.02, 1.03, 0.05, 0.3]])
    normals = torch.tensor([[0.0, 0.0, 1.0]] * 3)
    voxels = voxelize(points, normals, grid_of(CFG), CFG.max_voxels)
    assert voxels.point_voxel.tolist() == [0, -1, 0]
    assert torch.allclose(voxels.features[0], torch.tensor([1.01, 1.015, 0.025, 0, 0, 1, 0.4]))


def test_preprocessing_does_not_depend_on_point_order(kitti_sweeps, rng):
    points = open_dataset(kitti_sweeps, "07")[1]
    a = preprocess_sweep(torch.from_numpy(points.copy()), CFG)
    b = preprocess_sweep(torch.from_numpy(points[rng.permutation(len(points))].copy()), CFG)
    assert torch.equal(a.coords, b.coords) and torch.equal(a.counts, b.counts)
    assert torch.allclose(a.features, b.features, atol=1e-5)


def test_empty_sweeps_and_bad_shapes():
    from selfvoxelo.errors import SelfVoxeLOError
    from selfvoxelo.preprocess import voxelize_sweeps

    batch = voxelize_sweeps([np.zeros((0, 4), np.float32), np.array([[500.0, 0, 0, 0]], np.float32)], CFG)
    assert batch.features.shape == (0, 7) and batch.batch_size == 2
    with pytest.raises(SelfVoxeLOError, match=r"\[N, 4\] array .* got shape \(5, 3\)"):
        voxelize_sweeps([np.zeros((5, 3), np.float32)], CFG)
