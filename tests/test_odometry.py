import json
import logging
import subprocess
import sys

import numpy as np
import pytest
import torch

from selfvoxelo import geometry as g
from selfvoxelo.datasets import open_dataset
from selfvoxelo.errors import ConfigError, DataError
from selfvoxelo.evaluation import score_directories
from selfvoxelo.odometry import (
    MotionGuard,
    OdometryMethod,
    OdometryPipeline,
    RegistrationFailed,
    available_methods,
    make_method,
    parse_frames,
    write_results,
)

CLASSIC = ["constant-velocity", "icp-po2po", "icp-po2pl", "gicp", "kiss-icp"]


def per_frame_errors(result):
    err = g.inverse_pose(g.relative_poses(result.poses)) @ g.relative_poses(result.ground_truth)
    return np.linalg.norm(err[:, :3, 3], axis=1), np.degrees(g.rotation_angle(err[:, :3, :3]))


def test_gicp_on_real_kitti_07_within_a_centimetre(kitti_sweeps):
    seq = open_dataset(kitti_sweeps, "07")
    result = OdometryPipeline(seq, make_method("gicp"), progress=False).run()
    t_err, r_err = per_frame_errors(result)
    assert len(t_err) == 4 and np.all(t_err < 0.01), t_err
    assert np.all(r_err < 0.1), r_err
    assert not result.fallbacks


@pytest.mark.parametrize("method", CLASSIC)
def test_every_method_writes_a_trajectory_the_evaluator_reads(kitti_sweeps, tmp_path, method):
    seq = open_dataset(kitti_sweeps, "00")
    result = OdometryPipeline(seq, make_method(method), progress=False).run()
    metrics = write_results(tmp_path, result)
    for name in ("00.txt", "00_tum.txt", "timing.json", "metrics.json", "config.yaml", "00_trajectory.png"):
        assert (tmp_path / name).is_file(), name
    # NN.txt is in the camera-0 frame: converting back with Tr gives the pipeline's LiDAR poses.
    on_disk = g.read_kitti_poses(tmp_path / "00.txt")
    assert np.allclose(g.camera_to_lidar(on_disk, seq.lidar_to_camera), result.poses, atol=1e-6)
    stamps, tum = g.read_tum_poses(tmp_path / "00_tum.txt")
    assert np.allclose(tum, result.poses, atol=1e-6) and np.allclose(stamps, seq.timestamps)
    # The devkit-style evaluator reads the folder against KITTI's ground-truth files.
    score = score_directories(kitti_sweeps / "poses", tmp_path, ["00"])[0]
    assert score.to_dict()["frames"] == 11
    assert json.loads((tmp_path / "metrics.json").read_text())["sequences"]["00"]["ate"] == pytest.approx(
        score.ate, abs=1e-5
    )
    timing = json.loads((tmp_path / "timing.json").read_text())
    assert timing["frames"] == 11 and set(timing["ms_per_frame"]) >= {
        "total",
        "voxelize",
        "features",
        "regression",
        "mapping",
    }
    assert timing["threads"] >= 1 and timing["device"] == "cpu"
    steps = np.linalg.norm(np.diff(result.poses[:, :3, 3], axis=0), axis=1)
    if method == "constant-velocity":
        assert np.allclose(steps, 0)  # no measurement: it never moves
    else:
        # 00 moves 0.7-0.8 m a frame (its ground truth is loose there: no tighter check, see data README)
        assert np.all((steps > 0.55) & (steps < 0.95)), steps
    assert metrics["sequences"]["00"]["frames"] == 11


def test_frames_slice(kitti_sweeps, tmp_path):
    seq = open_dataset(kitti_sweeps, "00")
    frames = parse_frames("3:8", len(seq))
    result = OdometryPipeline(seq, make_method("gicp"), frames, progress=False).run()
    assert len(result.poses) == 5 and np.allclose(result.poses[0], np.eye(4))
    gt = result.ground_truth
    assert np.allclose(gt[0], np.eye(4)) and np.allclose(gt[-1], g.inverse_pose(seq.poses[3]) @ seq.poses[7])
    with pytest.raises(ConfigError, match="need at least 2"):
        parse_frames("5:6", len(seq))
    with pytest.raises(ConfigError, match="expected A:B"):
        parse_frames("five", len(seq))


def test_frames_with_a_step_run_at_a_lower_rate(kitti_sweeps, tmp_path):
    """`A:B:S` runs every S-th sweep: the method is told the time between the sweeps it gets, and
    the result's ground truth and timestamps are those sweeps'."""
    seq = open_dataset(kitti_sweeps, "00")
    intervals = []

    class Recorder(OdometryMethod):
        name = "recorder"

        def register(self, points, timer, prior=None, interval_s=0.1):
            intervals.append(interval_s)
            return np.eye(4)

    frames = parse_frames("1::3", len(seq))
    assert list(frames) == [1, 4, 7, 10]
    result = OdometryPipeline(seq, Recorder(), frames, progress=False).run()
    times = np.asarray(seq.timestamps)
    assert np.allclose(intervals[1:], times[[4, 7, 10]] - times[[1, 4, 7]])
    assert 0.25 < intervals[1] < 0.35  # KITTI records at 10 Hz
    assert np.allclose(result.timestamps, times[[1, 4, 7, 10]])
    assert np.allclose(result.ground_truth[-1], g.inverse_pose(seq.poses[1]) @ seq.poses[10])
    write_results(tmp_path, result)
    stamps, _ = g.read_tum_poses(tmp_path / "00_tum.txt")
    assert np.allclose(stamps, times[[1, 4, 7, 10]])
    for bad, message in (
        ("::0", "positive whole number"),
        ("::-2", "positive whole number"),
        ("1:2:3:4", "expected A:B or A:B:S"),
    ):
        with pytest.raises(ConfigError, match=message):
            parse_frames(bad, len(seq))


class JumpyMethod(OdometryMethod):
    """Moves 1 m a frame, except one absurd 20 m jump on frame 3."""

    name = "jumpy"

    def reset(self):
        self.k = 0

    def register(self, points, timer, prior=None, interval_s=0.1):
        self.k += 1
        if self.k == 1:
            return None
        return g.make_pose(np.eye(3), [20.0 if self.k == 4 else 1.0, 0, 0])


class FakeSequence:
    name = "fake"
    poses = None
    lidar_to_camera = np.eye(4)

    def __init__(self, sweeps):
        self.sweeps = sweeps
        self.timestamps = np.arange(len(sweeps)) * 0.1

    def __len__(self):
        return len(self.sweeps)

    def __getitem__(self, i):
        return self.sweeps[i]


def test_jump_above_bound_falls_back_with_a_warning(caplog, rng):
    seq = FakeSequence([rng.normal(size=(500, 4)).astype(np.float32)] * 6)
    with caplog.at_level(logging.WARNING, logger="selfvoxelo"):
        result = OdometryPipeline(seq, JumpyMethod(), guard=MotionGuard(max_speed_mps=40.0), progress=False).run()
    assert [f for f, _ in result.fallbacks] == [3]
    assert "jump of 20.00 m in 0.10 s exceeds 4.0 m" in caplog.text
    assert np.allclose(result.poses[-1][:3, 3], [5.0, 0, 0])  # the jump became the last motion, 1 m


def test_the_guard_bounds_are_rates_over_the_time_between_sweeps(rng):
    """The 20 m jump is refused 0.1 s after the sweep before and accepted 0.6 s after it (a sweep
    dropped in between: 40 m/s allows 24 m); a 12 deg turn is refused at 10 Hz, not at 5 Hz."""
    seq = FakeSequence([rng.normal(size=(500, 4)).astype(np.float32)] * 6)
    seq.timestamps = np.array([0.0, 0.1, 0.2, 0.8, 0.9, 1.0])
    result = OdometryPipeline(seq, JumpyMethod(), progress=False).run()
    assert not result.fallbacks
    assert np.allclose(result.poses[-1][:3, 3], [24.0, 0, 0])
    turn = g.make_pose(g.so3_exp(np.radians([0.0, 0.0, 12.0])), [1.0, 0, 0])
    assert "turn of 12.0 deg in 0.10 s exceeds 10.0 deg" in MotionGuard().check(turn, 0.1)
    assert MotionGuard().check(turn, 0.2) is None


class OneMotionThenFails(OdometryMethod):
    """1 m forward on the first pair, then no registration; keeps the priors it is given."""

    name = "one-motion"

    def reset(self):
        self.k, self.priors = 0, []

    def register(self, points, timer, prior=None, interval_s=0.1):
        self.k += 1
        self.priors.append(prior)
        if self.k == 1:
            return None
        if self.k == 2:
            return g.make_pose(g.so3_exp(np.radians([0.0, 0.0, 2.0])), [1.0, 0, 0])
        raise RegistrationFailed("no registration")


def test_constant_velocity_carries_the_last_motion_over_the_time_between_sweeps(rng):
    """After a 1 m, 2 deg motion in 0.1 s, a sweep 0.3 s later (two dropped) gets three times that
    twist as its prior and, when it fails, as its motion; the next, 0.1 s on, the motion as it was."""
    seq = FakeSequence([rng.normal(size=(500, 4)).astype(np.float32)] * 4)
    seq.timestamps = np.array([0.0, 0.1, 0.4, 0.5])
    method = OneMotionThenFails()
    result = OdometryPipeline(seq, method, progress=False).run()
    step = g.make_pose(g.so3_exp(np.radians([0.0, 0.0, 2.0])), [1.0, 0, 0])
    assert np.allclose(method.priors[2], step @ step @ step, atol=1e-12)
    motions = g.relative_poses(result.poses)
    assert np.allclose(motions[1], step @ step @ step, atol=1e-12)
    assert np.allclose(motions[2], step, atol=1e-12)
    assert [f for f, _ in result.fallbacks] == [2, 3]


def test_too_few_points_falls_back_and_recovers(kitti_sweeps, caplog):
    real = open_dataset(kitti_sweeps, "07")
    sweeps = [real[i] for i in range(5)]
    sweeps[2] = sweeps[2][:40]  # a near-empty sweep in the middle
    seq = FakeSequence(sweeps)
    with caplog.at_level(logging.WARNING, logger="selfvoxelo"):
        result = OdometryPipeline(seq, make_method("gicp"), progress=False).run()
    frames = [f for f, _ in result.fallbacks]
    assert frames == [2, 3]  # the sparse sweep, then the sweep with nothing sound to register against
    assert "points after 0.25 m downsampling" in caplog.text
    assert np.all(np.isfinite(result.poses))


def test_unknown_method_and_bad_init():
    with pytest.raises(ConfigError, match="unknown method 'nope'; available: .*gicp"):
        make_method("nope")
    with pytest.raises(ConfigError, match="--init must be identity or constant-velocity"):
        make_method("gicp", init="magic")
    assert set(CLASSIC) <= set(available_methods())


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "selfvoxelo", *args], capture_output=True, text=True)


def test_odometry_cli_and_its_errors(kitti_sweeps, tmp_path):
    out = run_cli(
        "odometry",
        "--data",
        str(kitti_sweeps),
        "--sequence",
        "07",
        "--method",
        "icp-po2pl",
        "--out",
        str(tmp_path / "run"),
        "--quiet",
    )
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "run" / "07.txt").is_file() and "icp-po2pl on 07: 5 frames" in out.stdout
    out = run_cli(
        "odometry", "--data", str(kitti_sweeps), "--sequence", "07", "--method", "nope", "--out", str(tmp_path)
    )
    assert (
        out.returncode == 2 and out.stderr.startswith("error: unknown method 'nope'") and "Traceback" not in out.stderr
    )
    empty = tmp_path / "empty_root" / "sequences" / "04" / "velodyne"
    empty.mkdir(parents=True)
    out = run_cli(
        "odometry",
        "--data",
        str(tmp_path / "empty_root"),
        "--sequence",
        "04",
        "--method",
        "gicp",
        "--out",
        str(tmp_path),
    )
    assert out.returncode == 2 and "holds no .bin sweeps" in out.stderr and "Traceback" not in out.stderr


def test_benchmark_cli_writes_tables_and_plots(kitti_sweeps, tmp_path):
    out = run_cli(
        "benchmark",
        "--data",
        str(kitti_sweeps),
        "--sequences",
        "07",
        "00",
        "--methods",
        "gicp",
        "kiss-icp",
        "--out",
        str(tmp_path),
        "--quiet",
    )
    assert out.returncode == 0, out.stderr
    table = (tmp_path / "table.md").read_text()
    assert "| gicp |" in table and "| kiss-icp |" in table and "07 t_rel" in table and "00 t_rel" in table
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results) == {"gicp", "kiss-icp"}
    assert set(results["gicp"]["sequences"]) == {"07", "00"} and results["gicp"]["timing"]["07"]["frames"] == 5
    assert (tmp_path / "plots" / "trajectories_07.png").is_file()
    assert (tmp_path / "runs" / "gicp" / "00" / "00.txt").is_file()


def test_net_and_mapping_on_real_kitti_07_with_the_shipped_model(kitti_sweeps):
    """net+mapping refines the shipped model's motions to under a centimetre per frame on real
    KITTI (the model was trained on simulated towns only); net alone is reported, not bounded."""
    from selfvoxelo.odometry.network import SHIPPED_MODEL

    assert SHIPPED_MODEL.is_file(), "the repository ships models/selfvoxelo-small-sim.pt"
    seq = open_dataset(kitti_sweeps, "07")
    result = OdometryPipeline(seq, make_method("net+mapping"), progress=False).run()
    t_err, r_err = per_frame_errors(result)
    assert np.all(t_err < 0.01), t_err
    assert np.all(r_err < 0.1), r_err
    timing = result.timer.summary("cpu", 2)["ms_per_frame"]
    assert timing["mapping"] > 0 and timing["features"] > 0
    net_only = OdometryPipeline(seq, make_method("net"), progress=False).run()
    assert np.all(np.isfinite(net_only.poses))


def test_the_map_seeded_by_constant_velocity_on_real_kitti_07(kitti_sweeps):
    """cv+mapping is net+mapping's back end with the last refined motion as its seed (the
    identity first, 9 cm short of these slow sweeps' first step): it needs no network, and on
    these five sweeps its map is as close to the truth as the network's."""
    seq = open_dataset(kitti_sweeps, "07")
    method = make_method("cv+mapping")
    result = OdometryPipeline(seq, method, progress=False).run()
    t_err, r_err = per_frame_errors(result)
    assert np.all(t_err < 0.01) and np.all(r_err < 0.1), (t_err, r_err)
    assert method.untrusted == 0
    timing = result.timer.summary("cpu", 2)["ms_per_frame"]
    assert timing["mapping"] > 0 and timing["features"] == 0
    assert method.settings()["seed"] == {"method": "constant-velocity"}


def shipped_model_with(**keys):
    """The shipped model in eval mode, with these inference keys of its `model` config changed."""
    from selfvoxelo.model import load_model
    from selfvoxelo.model.network import reading_with
    from selfvoxelo.odometry.network import SHIPPED_MODEL

    return reading_with(load_model(SHIPPED_MODEL).eval(), **keys)


def test_mapping_is_seeded_by_one_plain_reading_of_the_same_weights(kitti_sweeps):
    """net+mapping's network reads each pair once, one pass, not mirrored nor backwards, with the
    weights of the model it was given, which still reads as before; its motions are those of that
    reading."""
    from selfvoxelo.odometry.mapping import NetworkWithMapping
    from selfvoxelo.odometry.network import NetworkOdometry
    from selfvoxelo.odometry.timing import StageTimer

    model = shipped_model_with()
    shipped = model.config.model
    assert shipped.refine_passes == 3 and shipped.mirror_average and shipped.reverse_average
    mapping = NetworkWithMapping(model=model)
    seed = mapping.seed.model
    read = seed.config.model
    assert read.refine_passes == 1 and not read.mirror_average and not read.reverse_average
    assert model.config.model == shipped  # untouched
    assert seed.encoder is model.encoder
    prev, curr = (open_dataset(kitti_sweeps, "07")[i] for i in (0, 1))
    plain = NetworkOdometry(model=shipped_model_with(refine_passes=1, mirror_average=False, reverse_average=False))
    seeded, _, _ = mapping.seed.pair_motion(prev, curr, StageTimer())
    expected, _, _ = plain.pair_motion(prev, curr, StageTimer())
    full, _, _ = NetworkOdometry(model=model).pair_motion(prev, curr, StageTimer())
    assert np.allclose(seeded, expected, atol=1e-9)
    assert not np.allclose(seeded, full, atol=1e-6)
    assert NetworkWithMapping(model=model, seed_reading={}).seed.model.config == model.config


def test_odometry_keeps_as_many_voxels_of_a_sweep_as_the_inference_cap_says(kitti_sweeps):
    """`preprocess.inference_max_voxels` is how many voxels (the nearest) the net reads a sweep with,
    where training keeps `max_voxels`; unset, odometry keeps `max_voxels` too."""
    from selfvoxelo.config import load_config
    from selfvoxelo.model import build_model
    from selfvoxelo.odometry.network import NetworkOdometry
    from selfvoxelo.odometry.timing import StageTimer
    from selfvoxelo.preprocess import as_tensor, preprocess_sweep

    points = open_dataset(kitti_sweeps, "07")[0]
    small = load_config("small")
    cells = preprocess_sweep(as_tensor(points, "cpu"), small.preprocess.model_copy(update={"max_voxels": 10**6}))
    assert cells.features.shape[0] > 15000  # the caps below bite
    for inference_cap, kept in ((12000, 12000), (None, 9000), (10**6, cells.features.shape[0])):
        config = small.model_copy(
            update={
                "preprocess": small.preprocess.model_copy(
                    update={"max_voxels": 9000, "inference_max_voxels": inference_cap}
                )
            }
        )
        _, views = NetworkOdometry(model=build_model(config)).encode(points, StageTimer())
        assert views.sweep(0).features.shape[0] == kept
        assert preprocess_sweep(as_tensor(points, "cpu"), config.preprocess).features.shape[0] == 9000  # training's


def test_net_makes_the_configured_refinement_passes(kitti_sweeps):
    """With model.refine_passes 2 the pipeline's net gives the motions of predict_motion (which
    makes the passes without the pipeline's timing hooks), and not those of one pass."""
    from selfvoxelo.odometry.network import NetworkOdometry

    seq = open_dataset(kitti_sweeps, "07")
    sweeps = [seq[i] for i in range(3)]
    motions = {}
    for passes in (1, 2):
        model = shipped_model_with(refine_passes=passes)
        result = OdometryPipeline(seq, NetworkOdometry(model=model), range(3), progress=False).run()
        motions[passes] = g.relative_poses(result.poses)
        for i in (1, 2):
            R, t = model.predict_motion(sweeps[i - 1], sweeps[i])
            assert np.allclose(motions[passes][i - 1], g.inverse_pose(g.make_pose(R, t)), atol=1e-5)
        assert result.timer.summary("cpu", 2)["ms_per_frame"]["features"] > 0
    assert not np.allclose(motions[1], motions[2], atol=1e-4)


def test_mirror_average_reads_a_mirrored_pair_as_the_mirror_of_its_motion(kitti_sweeps):
    """Read mirrored too, the net's motion for the mirror image of a pair's voxels is the mirror of
    its motion for the pair (the two readings swap), which the plain reading is not: its own yaw
    does not turn with the scene. Through the pipeline, with the shipped passes, the mirror holds
    only nearly: the mirrored sweep's points are voxelised anew (their normals and the nearest-voxel
    cap need not mirror exactly), and each pass moves the previous sweep's points and voxelises
    them again. There the asymmetry stays within 2 cm (a fifth of these sweeps' 0.1 m step) and a
    quarter of the plain reading's."""
    from selfvoxelo.geometry import MIRROR_Y, mirror_y
    from selfvoxelo.odometry.network import NetworkOdometry
    from selfvoxelo.odometry.timing import StageTimer
    from selfvoxelo.preprocess import voxelize_sweeps

    seq = open_dataset(kitti_sweeps, "07")
    prev, curr = seq[0], seq[1]
    exact, through_pipeline = {}, {}
    for mirrored in (False, True):
        model = shipped_model_with(mirror_average=mirrored, reverse_average=False, own_yaw_bias_deg=0.0)
        a, b = (voxelize_sweeps([s], model.config.preprocess) for s in (prev, curr))

        def read(a, b):
            views_a, views_b = model.views(a), model.views(b)
            with torch.no_grad():
                return g.make_pose(
                    *model.motion_from_bev(model.encode(views_a).bev, model.encode(views_b).bev, views_b)
                )

        exact[mirrored] = np.abs(MIRROR_Y @ read(a.mirrored_y(), b.mirrored_y()) @ MIRROR_Y - read(a, b)).max()
        net = NetworkOdometry(model=model)
        motion, _, _ = net.pair_motion(prev, curr, StageTimer())
        of_mirror, _, _ = net.pair_motion(mirror_y(prev), mirror_y(curr), StageTimer())
        through_pipeline[mirrored] = np.abs(MIRROR_Y @ of_mirror @ MIRROR_Y - motion).max()
    assert exact[True] < 1e-5 < 1e-3 < exact[False], exact
    assert through_pipeline[True] < min(0.02, 0.25 * through_pipeline[False]), through_pipeline


def test_reverse_average_reads_a_reversed_pair_as_the_inverse_rotation(kitti_sweeps):
    """Read backwards too, the net's rotation for a pair taken in the other order is exactly the
    inverse of its rotation for the pair (the chordal mean of R_ab and R_ba^T, transposed, is that
    of R_ba and R_ab^T), which the forward reading alone is not, and a step there and back nearly
    cancels; one pass, so that no pass moves a sweep the two orders move differently."""
    seq = open_dataset(kitti_sweeps, "07")
    a, b = seq[0], seq[1]
    mismatch, undone = {}, {}
    for backwards in (False, True):
        model = shipped_model_with(reverse_average=backwards, refine_passes=1)
        (R_ab, t_ab), (R_ba, t_ba) = model.predict_motion(a, b), model.predict_motion(b, a)
        mismatch[backwards] = np.abs(R_ba @ R_ab - np.eye(3)).max()
        undone[backwards] = np.abs(R_ba @ t_ab + t_ba).max()  # what is left of a step there and back
    assert mismatch[True] < 1e-9 < 1e-5 < mismatch[False], mismatch
    assert undone[True] < 1e-3 < 0.01 < undone[False], undone


def test_net_without_checkpoint_or_shipped_model(monkeypatch, tmp_path):
    from selfvoxelo.odometry import network

    monkeypatch.setattr(network, "SHIPPED_MODEL_PLACES", (tmp_path / "missing.pt",))
    with pytest.raises(ConfigError, match="method net needs --checkpoint"):
        make_method("net")
    installed = tmp_path / "share" / "selfvoxelo" / "models" / network.SHIPPED_MODEL.name
    installed.parent.mkdir(parents=True)
    installed.write_bytes(network.SHIPPED_MODEL.read_bytes())
    monkeypatch.setattr(network, "SHIPPED_MODEL_PLACES", (tmp_path / "missing.pt", installed))
    assert network.resolve_checkpoint(None) == installed
    with pytest.raises(DataError, match="no such checkpoint file"):
        make_method("net", checkpoint=tmp_path / "nope.pt")


def test_simulated_sequence_every_method(sim_root, tmp_path):
    """Every method, the network ones included, runs on a short simulated sequence and writes files
    the evaluator reads."""
    for method in CLASSIC + ["net", "net+mapping", "cv+mapping"]:
        seq = open_dataset(sim_root, "00")
        result = OdometryPipeline(seq, make_method(method), progress=False).run()
        write_results(tmp_path / method, result)
        score = score_directories(sim_root / "poses", tmp_path / method, ["00"])[0]
        assert score.to_dict()["frames"] == 60
        if method in ("icp-po2pl", "gicp", "kiss-icp", "net+mapping", "cv+mapping"):  # net alone: see the benchmark
            t_err, _ = per_frame_errors(result)
            assert np.median(t_err) < 0.1, (method, np.median(t_err))


class ScriptedMotions:
    """Stands in for the network inside net+mapping: replays given motions (None for the first
    sweep; an exception in the list is raised, as a network that cannot encode a sweep does)."""

    name = "scripted"

    def __init__(self, motions):
        self.motions, self.k = motions, 0

    def reset(self):
        self.k = 0

    def settings(self):
        return {"scripted": True}

    def register(self, points, timer, prior=None, interval_s=0.1):
        self.k += 1
        motion = None if self.k == 1 else self.motions[self.k - 2]
        if isinstance(motion, Exception):
            raise motion
        return motion


def test_mapping_keeps_the_prediction_when_registration_is_not_trusted(kitti_sweeps, caplog):
    """A registration that lands far from the prediction (here: the truth, 0.8 m away from a wrong
    guess) with no trusted motion before it to agree with, or that has too few inliers, is not
    trusted: the frame keeps the network's motion, with a warning, the map restarts there, and the
    next frames are refined again. Where the last frame's trusted motion agrees with the
    registration (constant velocity), it vouches for it instead."""
    from selfvoxelo.odometry.mapping import NetworkWithMapping

    seq = open_dataset(kitti_sweeps, "07")
    truth = g.relative_poses(seq.poses)
    for wrong_frame in (0, 1):  # the first motion has no trusted one before it; the second has
        wrong = truth.copy()
        wrong[wrong_frame, 0, 3] += 0.8
        method = NetworkWithMapping(max_disagreement_mps=5.0)
        method.seed = ScriptedMotions(list(wrong))
        with caplog.at_level(logging.WARNING, logger="selfvoxelo"):
            result = OdometryPipeline(seq, method, progress=False).run()
        motions = g.relative_poses(result.poses)
        if wrong_frame == 0:
            assert np.allclose(motions[0], wrong[0], atol=1e-5)  # kept (to rounding), not replaced by the registration
            assert method.untrusted == 1 and method.vouched == 0 and "not trusted" in caplog.text
        else:
            assert method.untrusted == 0 and method.vouched == 1
        for k in (1, 2, 3) if wrong_frame == 0 else range(4):  # within the ground truth's own 1-2 cm here
            assert np.linalg.norm(motions[k, :3, 3] - truth[k, :3, 3]) < 0.02, k
    starved = NetworkWithMapping(min_inliers=10**9)
    starved.seed = ScriptedMotions(list(truth))
    OdometryPipeline(seq, starved, progress=False).run()
    assert starved.untrusted == 4


def test_the_maps_bounds_are_rates_over_the_time_between_sweeps(kitti_sweeps):
    """The bound on how far a registration may move from its seed is a speed: 5 m/s refuses a
    seed 0.8 m off 0.1 s after the sweep before, and trusts the registration from it when the
    same sweeps are stamped 0.2 s apart (1 m)."""
    from selfvoxelo.odometry.mapping import NetworkWithMapping

    truth = g.relative_poses(open_dataset(kitti_sweeps, "07").poses)
    wrong = truth.copy()
    wrong[0, 0, 3] += 0.8
    untrusted = {}
    for interval in (0.1, 0.2):
        seq = open_dataset(kitti_sweeps, "07")
        seq.timestamps = np.arange(len(seq)) * interval
        method = NetworkWithMapping(max_disagreement_mps=5.0)
        method.seed = ScriptedMotions(list(wrong))
        result = OdometryPipeline(seq, method, progress=False).run()
        untrusted[interval] = method.untrusted
    assert untrusted == {0.1: 1, 0.2: 0}
    assert np.linalg.norm(g.relative_poses(result.poses)[0, :3, 3] - truth[0, :3, 3]) < 0.02


# The back end's rescues, one at a time: a second start from the last motion, a retry from the coarse map.
ONLY_THE_SEEDS_START = {"second_start_m": float("inf"), "second_start_deg": float("inf")}


@pytest.mark.parametrize(
    "seed_inliers, last_inliers, margin, kept",
    [
        (1000, 985, 0.02, "last motion"),  # within 2 % of the 1000-point sweep: a tie, which the last motion takes
        (1000, 975, 0.02, "seed"),  # the seed's fit keeps 2.5 % more: it wins
        (900, 950, 0.02, "last motion"),
        (1000, 985, 0.0, "seed"),  # no margin: plain "more inliers"
    ],
)
def test_two_starts_ties_go_to_the_last_motion(monkeypatch, seed_inliers, last_inliers, margin, kept):
    """Of the fits from the seed and from the last motion, the one with more inliers is kept, and
    one within `last_motion_margin` of the sweep's points counts as a tie, which the last motion
    takes: on a road that looks the same a few metres on, a fit short of the motion keeps a few
    more inliers by chance (README, "At a lower rate"). The fits here are scripted by their start."""
    import small_gicp

    from selfvoxelo.odometry import mapping

    seed_start, last_start = np.eye(4), g.make_pose(np.eye(3), [2.0, 0, 0])

    class Fit:
        def __init__(self, start):
            self.T_target_source = start
            self.num_inliers = seed_inliers if start[0, 3] == 0 else last_inliers
            self.converged = True

    monkeypatch.setattr(mapping.small_gicp, "align", lambda target, source, start, **options: Fit(start))
    method = mapping.ConstantVelocityWithMapping(last_motion_margin=margin)
    cloud = small_gicp.PointCloud(np.zeros((1000, 3)))
    fit = method._align(cloud, [seed_start, last_start])
    assert fit.T_target_source is (last_start if kept == "last motion" else seed_start)
    assert method.second_starts == 1 and method.second_starts_kept == int(kept == "last motion")
    assert method.retried == 0  # both fits converged with most of the sweep: no coarse retry


@pytest.mark.parametrize("rescue", ["coarse map", "last motion"])
def test_a_seed_beyond_the_maps_reach_is_rescued(kitti_sweeps, tmp_path, rescue):
    """A seed 3 m off is beyond the reach of the map's 1 m voxels: registered from it alone, real
    KITTI 07's last sweep stays metres off. The back end registers from the last motion too when
    the seed is far from it, and keeps the fit with more inliers; and a fit with few inliers is
    tried again from an alignment to its coarse map (4 m voxels). Either finds the truth, and
    the frames seeded well pay for neither."""
    from selfvoxelo.odometry.mapping import NetworkWithMapping

    seq = open_dataset(kitti_sweeps, "07")
    truth = g.relative_poses(seq.poses)
    wrong = truth.copy()
    wrong[3, 0, 3] += 3.0
    neither = {"coarse_voxel": 0.0, **ONLY_THE_SEEDS_START}
    one = {"coarse_voxel": 4.0, **ONLY_THE_SEEDS_START} if rescue == "coarse map" else {"coarse_voxel": 0.0}
    errors = {}
    for name, options in (("neither", neither), ("one", one)):
        method = NetworkWithMapping(**options)
        method.seed = ScriptedMotions(list(wrong))
        result = OdometryPipeline(seq, method, progress=False).run()
        errors[name], _ = per_frame_errors(result)
    assert errors["neither"][3] > 1.0  # stuck near the seed
    assert np.all(errors["one"] < 0.02), errors["one"]
    if rescue == "coarse map":
        assert method.retried == 1 and method.retries_kept == 1 and method.second_starts == 0
    else:
        assert method.second_starts == 1 and method.second_starts_kept == 1 and method.retried == 0
    write_results(tmp_path, result)  # the counts reach timing.json
    counts = json.loads((tmp_path / "timing.json").read_text())["counts"]
    assert counts == method.counts() and counts["untrusted"] == 0
    OdometryPipeline(seq, method, progress=False).run()
    assert method.counts() == counts  # per run: a reset starts them again


@pytest.mark.parametrize("method", ["net+mapping", "cv+mapping"])
def test_the_map_at_a_third_of_kittis_rate(kitti_sweeps, method):
    """Every third real sweep of KITTI 00 (3.3 Hz: steps of 2.1-2.4 m, beyond the map's 1 m voxels
    from the identity, where cv+mapping starts) registers within 3 cm and 0.1 deg of a pairwise
    GICP of the raw sweeps started from the ground truth. The ground truth itself is 20-50 cm off
    these steps (data README), and GICP and point-to-plane ICP from it differ by up to 2 cm."""
    import small_gicp

    seq = open_dataset(kitti_sweeps, "00")
    frames = parse_frames("::3", len(seq))
    result = OdometryPipeline(seq, make_method(method), frames, progress=False).run()
    motions = g.relative_poses(result.poses)
    sweeps = [seq[i][:, :3].astype(np.float64) for i in frames]
    assert len(motions) == 3
    for k, truth in enumerate(g.relative_poses(result.ground_truth)):
        reference = small_gicp.align(
            sweeps[k],
            sweeps[k + 1],
            init_T_target_source=truth,
            registration_type="GICP",
            downsampling_resolution=0.25,
            max_correspondence_distance=1.0,
            num_threads=2,
        )
        error = g.inverse_pose(reference.T_target_source) @ motions[k]
        assert g.translation_norm(error) < 0.03 and np.degrees(g.rotation_angle(error[:3, :3])) < 0.1, (k, error)
        assert 2.0 < g.translation_norm(motions[k]) < 2.5
    assert not result.fallbacks


def test_mapping_starts_from_a_rigid_guess_whatever_its_seed(kitti_sweeps):
    """small_gicp keeps the non-rigid part of its initial guess, so a seed that is not quite a
    rotation (a float32 one, or the last motion repeated: cv+mapping) would pass it on to every
    later pose. The back end makes the guess rigid, and every refined pose stays so."""
    from selfvoxelo.odometry.mapping import NetworkWithMapping

    seq = open_dataset(kitti_sweeps, "07")
    skewed = g.relative_poses(seq.poses).copy()
    skewed[:, :3, :3] *= 1.001  # a rotation scaled by 1.001: no rigid motion
    method = NetworkWithMapping()
    method.seed = ScriptedMotions(list(skewed))
    result = OdometryPipeline(seq, method, progress=False).run()
    R = result.poses[:, :3, :3]
    assert np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max() < 1e-9
    t_err, _ = per_frame_errors(result)
    assert np.all(t_err < 0.01), t_err


def test_mapping_after_a_pipeline_fallback(kitti_sweeps):
    """After a frame the pipeline replaced by constant velocity, the map holds no sweep at a refused
    pose, and a network that lost its previous sweep still gets the map's refinement, seeded by
    the prior. Every sweep is a keyframe here (keyframe_m 1 cm), so a misplaced one would be in
    the map the next frame registers to."""
    from selfvoxelo.odometry.mapping import NetworkWithMapping

    seq = open_dataset(kitti_sweeps, "07")
    truth = g.relative_poses(seq.poses)
    # Frame 2: the network fails; frame 3: it has no previous sweep (None), as NetworkOdometry does.
    method = NetworkWithMapping(keyframe_m=0.01)
    method.seed = ScriptedMotions([truth[0], RegistrationFailed("too few voxels"), None, truth[3]])
    result = OdometryPipeline(seq, method, progress=False).run()
    assert [index for index, _ in result.fallbacks] == [2]  # frame 3 registered, seeded by the prior
    refined = g.inverse_pose(result.poses[1]) @ result.poses[3]  # to the map, whatever frame 2's error
    assert np.linalg.norm(refined[:3, 3] - (truth[1] @ truth[2])[:3, 3]) < 0.02
    # Frame 2: a 5 m jump, which the pipeline's guard refuses (over 4 m) after the registration
    # kept or refined it: that sweep must not stay in the map at that pose, or frame 3 would
    # register to it and be refused too. (Without the back end's rescues, which would find the truth.)
    jump = truth.copy()
    jump[1, 0, 3] += 5.0
    untrusted = []
    for frames in (range(3), range(5)):
        method = NetworkWithMapping(keyframe_m=0.01, coarse_voxel=0.0, **ONLY_THE_SEEDS_START)
        method.seed = ScriptedMotions(list(jump))
        result = OdometryPipeline(seq, method, frames, progress=False).run()
        untrusted.append(method.untrusted)
    assert [index for index, _ in result.fallbacks] == [2]
    assert untrusted[1] == untrusted[0]  # none after the jump
    motions = g.relative_poses(result.poses)
    for k in (2, 3):
        assert np.linalg.norm(motions[k, :3, 3] - truth[k, :3, 3]) < 0.02, k


def test_device_names_are_checked_in_one_line():
    import torch

    from selfvoxelo.devices import torch_device

    assert torch_device("cpu") == torch.device("cpu")
    with pytest.raises(ConfigError, match="--device gpu: not a device"):
        torch_device("gpu")
    with pytest.raises(ConfigError, match="--device meta: selfvoxelo runs on cpu or cuda"):
        torch_device("meta")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="--device cuda:0: no CUDA device is available"):
            torch_device("cuda:0")
