import logging

import numpy as np
import pytest

from selfvoxelo import geometry as g
from selfvoxelo.datasets import KittiWriter, open_dataset
from selfvoxelo.datasets.kitti_calib import write_calib
from selfvoxelo.errors import DataError

TR = g.make_pose(g.so3_exp(np.array([1.2, -1.2, 1.2])), np.array([-0.01, -0.07, -0.3]))
P0 = np.array([[718.856, 0, 607.19, 0], [0, 718.856, 185.2, 0], [0, 0, 1, 0]])


def random_sweep(rng, n=1000):
    pts = rng.uniform(-30, 30, size=(n, 4)).astype(np.float32)
    pts[:, 3] = rng.uniform(0, 1, n)
    return pts


def make_kitti(root, rng, n=4, sequence="03", poses=True):
    writer = KittiWriter(root, sequence, TR, {"P0": P0})
    truth = []
    for i in range(n):
        pose = g.make_pose(g.so3_exp(np.array([0, 0, 0.05 * i])), np.array([1.0 * i, 0.1 * i, 0]))
        truth.append(pose)
        writer.add(random_sweep(rng), 0.1 * i, pose if poses else None)
    writer.close()
    return np.stack(truth)


# ---- KITTI ---------------------------------------------------------------------------------


def test_real_kitti_07_sweeps(real_kitti):
    seq = open_dataset(real_kitti, "07")
    assert len(seq) == 5
    for points in seq:
        assert points.dtype == np.float32 and points.shape[1] == 4
        assert 115_000 < len(points) < 130_000
        assert points[:, 3].min() >= 0 and points[:, 3].max() <= 1
    steps = np.diff(seq.poses[:, :3, 3], axis=0)
    # The car pulls away along the LiDAR's +x (forward) axis, 0.09-0.10 m a frame.
    assert np.all((steps[:, 0] > 0.085) & (steps[:, 0] < 0.105))
    assert np.all(np.abs(steps[:, 1:]) < 0.02)
    assert np.allclose(seq.timestamps, np.arange(5) * 0.1)  # 07 here ships without times.txt


def test_real_kitti_00_reads_times(real_kitti):
    seq = open_dataset(real_kitti / "sequences" / "00")
    assert seq.name == "00" and len(seq) == 11
    assert seq.timestamps[1] == pytest.approx(0.1037359)


def test_the_simulated_sample_reads_as_the_real_one(sim_kitti):
    """The simulated stand-in for the real sample: 07 pulls away slowly along +x, 00 drives at speed,
    each sweep about as many points as a real one, with times read from times.txt."""
    slow, fast = open_dataset(sim_kitti, "07"), open_dataset(sim_kitti / "sequences" / "00")
    assert (len(slow), len(fast), fast.name) == (5, 11, "00")
    for points in slow:
        assert points.dtype == np.float32 and points.shape[1] == 4 and 100_000 < len(points) < 130_000
        assert points[:, 3].min() >= 0 and points[:, 3].max() <= 1
    assert np.all(
        (np.diff(slow.poses[:, :3, 3], axis=0)[:, 0] > 0.08) & (np.diff(slow.poses[:, :3, 3], axis=0)[:, 0] < 0.2)
    )
    assert np.all(np.linalg.norm(np.diff(fast.poses[:, :3, 3], axis=0), axis=1) > 0.55)
    assert np.allclose(np.diff(fast.timestamps), 0.1, atol=1e-6)


def test_kitti_written_then_read_back(tmp_path, rng):
    truth = make_kitti(tmp_path, rng)
    seq = open_dataset(tmp_path, 3)
    assert seq.name == "03" and len(seq) == 4
    assert np.allclose(seq.poses, truth, atol=1e-6)  # camera frame on disk, LiDAR frame in memory
    on_disk = g.read_kitti_poses(tmp_path / "poses" / "03.txt")
    assert np.allclose(on_disk, g.lidar_to_camera(truth, TR), atol=1e-6)
    assert np.allclose(seq.lidar_to_camera, TR, atol=1e-9)


def test_written_files_take_the_umask_mode(tmp_path, rng):
    """Atomic writes go through a temporary file, which mkstemp makes 0600; the renamed file must
    read as any other file this process writes (a dataset shared with another user, say)."""
    import os

    make_kitti(tmp_path, rng)
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    expected = plain.stat().st_mode & 0o777
    written = [tmp_path / "poses" / "03.txt", *sorted((tmp_path / "sequences" / "03" / "velodyne").iterdir())]
    assert {oct(os.stat(p).st_mode & 0o777) for p in written} == {oct(expected)}


def test_kitti_without_poses(tmp_path, rng):
    make_kitti(tmp_path, rng, sequence="11", poses=False)
    seq = open_dataset(tmp_path, "11")
    assert seq.poses is None and len(seq) == 4


def test_kitti_streams_sweeps(tmp_path, rng, monkeypatch):
    make_kitti(tmp_path, rng, n=6)
    from selfvoxelo.datasets import kitti

    reads = []
    original = kitti.read_bin
    monkeypatch.setattr(kitti, "read_bin", lambda p: reads.append(p) or original(p))
    seq = open_dataset(tmp_path, "03")
    assert reads == []  # opening reads no sweep
    seq[4]
    assert len(reads) == 1 and reads[0].name == "000004.bin"


def test_kitti_root_with_several_sequences_needs_one(tmp_path, rng):
    make_kitti(tmp_path, rng, sequence="00")
    make_kitti(tmp_path, rng, sequence="01")
    with pytest.raises(DataError, match="choose one with --sequence"):
        open_dataset(tmp_path)
    with pytest.raises(DataError, match="sequences here: 00, 01"):
        open_dataset(tmp_path, "05")


# ---- bad input -----------------------------------------------------------------------------


def test_truncated_bin(tmp_path, rng):
    make_kitti(tmp_path, rng)
    path = tmp_path / "sequences" / "03" / "velodyne" / "000002.bin"
    path.write_bytes(path.read_bytes()[:-5])
    seq = open_dataset(tmp_path, "03")
    with pytest.raises(DataError, match=r"000002\.bin: size \d+ bytes is not a multiple of 16"):
        seq[2]


def test_missing_calib_and_missing_tr(tmp_path, rng):
    make_kitti(tmp_path, rng)
    calib = tmp_path / "sequences" / "03" / "calib.txt"
    write_calib(calib, TR, {"P0": P0})
    calib.write_text(calib.read_text().replace("Tr:", "Tx:"))
    with pytest.raises(DataError, match=r"calib\.txt: no Tr entry"):
        open_dataset(tmp_path, "03")
    calib.unlink()
    with pytest.raises(DataError, match=r"calib\.txt: calib\.txt not found"):
        open_dataset(tmp_path, "03")


def test_pose_count_mismatch(tmp_path, rng):
    make_kitti(tmp_path, rng)
    poses = tmp_path / "poses" / "03.txt"
    poses.write_text("".join(poses.read_text().splitlines(keepends=True)[:3]))
    with pytest.raises(DataError, match=r"03\.txt: holds 3 poses but the sequence has 4 sweeps"):
        open_dataset(tmp_path, "03")


def test_nan_points_dropped_with_one_warning(tmp_path, rng, caplog):
    pts = random_sweep(rng, 100)
    pts[[3, 50, 70], 1] = np.nan
    pts[9, 0] = np.inf
    pts.tofile(tmp_path / "000000.bin")
    seq = open_dataset(tmp_path)
    with caplog.at_level(logging.WARNING, logger="selfvoxelo"):
        out = seq[0]
    assert len(out) == 96
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "dropped 4 point(s)" in warnings[0].getMessage()


def test_empty_sweep(tmp_path):
    (tmp_path / "000000.bin").write_bytes(b"")
    with pytest.raises(DataError, match=r"000000\.bin: sweep holds no points"):
        open_dataset(tmp_path)[0]


def test_unrecognised_path(tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(DataError, match="no loader recognises this folder"):
        open_dataset(tmp_path)
    with pytest.raises(DataError, match="no such file or folder"):
        open_dataset(tmp_path / "missing")


def test_unreadable_pcd(tmp_path):
    (tmp_path / "1.pcd").write_text("this is not a pcd file\n")
    with pytest.raises(DataError, match=r"1\.pcd: unreadable PCD file"):
        open_dataset(tmp_path)[0]


# ---- folders of sweep files ----------------------------------------------------------------


def write_pcd(path, pts, intensity_scale=1.0):
    import pypcd4

    fields = ("x", "y", "z", "intensity")
    arr = pts.copy()
    arr[:, 3] *= intensity_scale
    pypcd4.PointCloud.from_points(arr, fields, (np.float32,) * 4).save(path)


def write_ply(path, pts):
    from plyfile import PlyData, PlyElement

    vertex = np.array([tuple(p) for p in pts], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("intensity", "f4")])
    PlyData([PlyElement.describe(vertex, "vertex")]).write(str(path))


@pytest.mark.parametrize("suffix", [".bin", ".pcd", ".ply", ".npy"])
def test_folder_of_each_type(tmp_path, rng, suffix):
    sweeps = [random_sweep(rng, 50 + i) for i in range(3)]
    for i, pts in enumerate(sweeps):
        path = tmp_path / f"{i + 1}{suffix}"  # 1, 2, 3 without zero padding: natural order matters
        if suffix == ".bin":
            pts.tofile(path)
        elif suffix == ".pcd":
            write_pcd(path, pts, intensity_scale=255.0)  # 0-255 intensities scale back to [0, 1]
        elif suffix == ".ply":
            write_ply(path, pts)
        else:
            np.save(path, pts)
    seq = open_dataset(tmp_path)
    assert len(seq) == 3 and seq.poses is None
    for i, pts in enumerate(sweeps):
        assert np.allclose(seq[i], pts, atol=1e-5)


def test_folder_natural_order_and_poses(tmp_path, rng):
    names = ["2.npy", "10.npy", "1.npy"]
    for name in names:
        np.save(tmp_path / name, np.full((5, 3), float(name.split(".")[0]), dtype=np.float32))
    poses = g.make_pose(np.tile(np.eye(3), (3, 1, 1)), np.arange(9.0).reshape(3, 3))
    g.write_tum_poses(tmp_path / "poses.tum", poses, np.array([5.0, 5.1, 5.2]))
    seq = open_dataset(tmp_path)
    assert [seq[i][0, 0] for i in range(3)] == [1.0, 2.0, 10.0]
    assert np.allclose(seq.poses, poses, atol=1e-6) and np.allclose(seq.timestamps, [5.0, 5.1, 5.2])
    assert np.all(seq[0][:, 3] == 0)  # no reflectance column -> zeros


def test_folder_poses_mismatch_and_mixed_types(tmp_path, rng):
    for i in range(3):
        random_sweep(rng).tofile(tmp_path / f"{i:06d}.bin")
    g.write_kitti_poses(tmp_path / "poses.txt", np.tile(np.eye(4), (2, 1, 1)))
    with pytest.raises(DataError, match=r"poses\.txt: holds 2 poses but the sequence has 3 sweeps"):
        open_dataset(tmp_path)
    np.save(tmp_path / "extra.npy", random_sweep(rng))
    with pytest.raises(DataError, match="mixes sweep types"):
        open_dataset(tmp_path)


# ---- Apollo-SouthBay -----------------------------------------------------------------------


def test_apollo_layout(tmp_path, rng):
    seq_dir = tmp_path / "TestData" / "BaylandsToSeafood" / "2018-10-05-11-12-12"
    (seq_dir / "pcds").mkdir(parents=True)
    (seq_dir / "poses").mkdir()
    sweeps = [random_sweep(rng, 40) for _ in range(3)]
    lines = []
    for i, pts in enumerate(sweeps, start=1):
        write_pcd(seq_dir / "pcds" / f"{i}.pcd", pts, intensity_scale=255.0)
        q = g.matrix_to_quat(g.so3_exp(np.array([0, 0, 0.1 * i])))
        lines.append(f"{i} {1538763132.0 + 0.1 * i:.3f} {i * 1.5} {-i * 0.5} 0.25 {q[1]} {q[2]} {q[3]} {q[0]}\n")
    (seq_dir / "poses" / "gt_poses.txt").write_text("".join(lines))
    seq = open_dataset(tmp_path)  # one sequence below the root: found
    assert seq.name == "TestData/BaylandsToSeafood/2018-10-05-11-12-12" and len(seq) == 3
    assert np.allclose(seq[1], sweeps[1], atol=1e-5)
    assert np.allclose(seq.poses[2, :3, 3], [4.5, -1.5, 0.25])
    assert np.allclose(seq.poses[0, :3, :3], g.so3_exp(np.array([0, 0, 0.1])))
    assert seq.timestamps[0] == pytest.approx(1538763132.1)
    same = open_dataset(seq_dir)
    assert len(same) == 3
    (seq_dir / "poses" / "gt_poses.txt").write_text("".join(lines[:2]))
    with pytest.raises(DataError, match="holds 2 poses but the sequence has 3 sweeps"):
        open_dataset(tmp_path)


# ---- ROS bags ------------------------------------------------------------------------------


def pointcloud2(typestore, pts, stamp_ns, with_intensity=True):
    PointField = typestore.types["sensor_msgs/msg/PointField"]
    PointCloud2 = typestore.types["sensor_msgs/msg/PointCloud2"]
    Header = typestore.types["std_msgs/msg/Header"]
    Time = typestore.types["builtin_interfaces/msg/Time"]
    names = ["x", "y", "z"] + (["intensity"] if with_intensity else [])
    # Pad each point to 20 bytes to check point_step handling.
    data = np.zeros((len(pts), 5), dtype=np.float32)
    data[:, : len(names)] = pts[:, : len(names)]
    fields = [PointField(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate(names)]
    stamp = Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    ros1 = "seq" in Header.__dataclass_fields__
    header = Header(seq=0, stamp=stamp, frame_id="velodyne") if ros1 else Header(stamp=stamp, frame_id="velodyne")
    return PointCloud2(
        header=header,
        height=1,
        width=len(pts),
        fields=fields,
        is_bigendian=False,
        point_step=20,
        row_step=20 * len(pts),
        data=data.view(np.uint8).reshape(-1),
        is_dense=True,
    )


@pytest.mark.parametrize("version", ["ros1", "ros2"])
def test_rosbag(tmp_path, rng, version):
    from rosbags.typesys import Stores, get_typestore

    sweeps = [random_sweep(rng, 30 + i) for i in range(4)]
    if version == "ros1":
        from rosbags.rosbag1 import Writer

        store = get_typestore(Stores.ROS1_NOETIC)
        path = tmp_path / "drive.bag"
        serialize = store.serialize_ros1
        writer = Writer(path)
    else:
        from rosbags.rosbag2 import Writer

        store = get_typestore(Stores.ROS2_HUMBLE)
        path = tmp_path / "drive"
        serialize = store.serialize_cdr
        writer = Writer(path, version=8)
    with writer:
        lidar = writer.add_connection("/velodyne_points", "sensor_msgs/msg/PointCloud2", typestore=store)
        other = writer.add_connection("/scan_other", "sensor_msgs/msg/PointCloud2", typestore=store)
        for i, pts in enumerate(sweeps):
            stamp = 1_000_000_000 + i * 100_000_000
            writer.write(lidar, stamp, serialize(pointcloud2(store, pts, stamp), "sensor_msgs/msg/PointCloud2"))
            writer.write(
                other, stamp + 1, serialize(pointcloud2(store, pts[:5], stamp, False), "sensor_msgs/msg/PointCloud2")
            )
    with pytest.raises(DataError, match="pass --topic: the bag holds 2 PointCloud2 topics"):
        open_dataset(path)
    seq = open_dataset(path, topic="/velodyne_points")
    assert len(seq) == 4 and seq.poses is None
    assert np.allclose(seq[2], sweeps[2])
    assert np.allclose(seq[0], sweeps[0])  # random access, backwards too
    assert seq.timestamps[1] == pytest.approx(1.1)
    no_intensity = open_dataset(path, topic="/scan_other")
    assert np.all(no_intensity[3][:, 3] == 0) and np.allclose(no_intensity[3][:, :3], sweeps[3][:5, :3])
    with pytest.raises(DataError, match="no PointCloud2 topic '/nope'"):
        open_dataset(path, topic="/nope")


def test_ground_truth_false_opens_no_poses_file(tmp_path, rng, monkeypatch):
    make_kitti(tmp_path, rng)
    from selfvoxelo.datasets import kitti

    def forbidden(path):
        raise AssertionError(f"read {path}")

    monkeypatch.setattr(kitti, "read_kitti_poses", forbidden)
    seq = open_dataset(tmp_path, "03", ground_truth=False)
    assert seq.poses is None and len(seq) == 4
    with pytest.raises(AssertionError):
        open_dataset(tmp_path, "03")
    # Nor calib.txt, which only places the poses: the sweeps alone train.
    (tmp_path / "sequences" / "03" / "calib.txt").unlink()
    assert len(open_dataset(tmp_path, "03", ground_truth=False)) == 4
    with pytest.raises(DataError, match="calib.txt"):
        open_dataset(tmp_path, "03")
