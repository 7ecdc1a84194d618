import json
import logging

import numpy as np
import pytest
import torch
from conftest import is_real, run_cli

from selfvoxelo import extras
from selfvoxelo import geometry as g
from selfvoxelo.datasets import open_dataset
from selfvoxelo.errors import ConfigError, DataError
from selfvoxelo.evaluation import score_directories
from selfvoxelo.extras import installed
from selfvoxelo.odometry import (
    MotionGuard,
    OdometryMethod,
    OdometryPipeline,
    RegistrationFailed,
    Runtime,
    available_methods,
    make_method,
    parse_frames,
    write_results,
)
from selfvoxelo.odometry.method import SweepUnusable

CLASSIC = ["zero-motion", "icp-po2po", "icp-po2pl", "gicp", "kiss-icp", "genz-icp"]
WRITTEN_HERE = ["ndt", "loam", "loam+mapping"]  # classic methods written in this package
MAD_ICP = pytest.param("mad-icp", marks=pytest.mark.skipif(not installed("mad_icp"), reason="make mad-icp"))


def per_frame_errors(result):
    err = g.inverse_pose(g.relative_poses(result.poses)) @ g.relative_poses(result.ground_truth)
    return np.linalg.norm(err[:, :3, 3], axis=1), np.degrees(g.rotation_angle(err[:, :3, :3]))


def test_gicp_on_07_within_a_centimetre_or_two(kitti_sweeps):
    """GICP scan to scan from the identity: within 1 cm a frame of real KITTI 07's ground truth,
    2.5 cm of the simulated sample's, whose steps grow to 0.17 m (from the identity a scan-to-scan
    registration falls a little short of a step, as its ring patterns match best at standstill)."""
    seq = open_dataset(kitti_sweeps, "07")
    result = OdometryPipeline(seq, make_method("gicp"), progress=False).run()
    t_err, r_err = per_frame_errors(result)
    assert len(t_err) == 4 and np.all(t_err < (0.01 if is_real(kitti_sweeps) else 0.025)), t_err
    assert np.all(r_err < 0.1), r_err
    assert not result.fallbacks


def test_genz_icp_on_07_and_its_options(kitti_sweeps):
    """GenZ-ICP with its authors' KITTI parameters: within 3.5 cm and 0.1 deg a frame of real 07's
    ground truth, 7.5 cm of the simulated sample's. GenZ-ICP 0.3.2 does not give the same
    trajectory twice in one process, even on one thread: its worst frame over ten runs was 1.2-2.7
    cm on real 07, 2.9-5.6 cm on the sample. Both bounds stay under the smallest step (9 cm), so a
    wrong frame or time convention, off by a whole step, still fails. Its options are typed like
    every method's."""
    seq = open_dataset(kitti_sweeps, "07")
    result = OdometryPipeline(seq, make_method("genz-icp"), progress=False).run()
    t_err, r_err = per_frame_errors(result)
    assert np.all(t_err < (0.035 if is_real(kitti_sweeps) else 0.075)), t_err
    assert np.all(r_err < 0.1), r_err
    assert not result.fallbacks
    with pytest.raises(ConfigError, match="method genz-icp: option preset: Input should be 'default', 'kitti'"):
        make_method("genz-icp", {"preset": "mars"})
    assert make_method("genz-icp", {"preset": "default"}).settings()["genz_icp_config"]["mapping"]["voxel_size"] == 0.3


@pytest.mark.parametrize("method", CLASSIC + WRITTEN_HERE + [MAD_ICP])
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
    if method == "zero-motion":
        assert np.allclose(steps, 0)  # no measurement: it never moves
    elif is_real(kitti_sweeps):
        # real 00 moves 0.7-0.8 m a frame (its ground truth is loose there: no tighter check)
        assert np.all((steps > 0.55) & (steps < 0.95)), steps
    else:
        # simulated 00 moves 0.6-0.75 m a frame; from the identity, point-to-point ICP reads under
        # half of each step there (the simulator's perfect rings match best at standstill), where
        # on real KITTI it reads them whole
        true_steps = np.linalg.norm(np.diff(result.ground_truth[:, :3, 3], axis=0), axis=1)
        assert 0.4 < steps.sum() / true_steps.sum() < 1.1, steps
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
    raw_sweeps = False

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


class SteadyMethod(OdometryMethod):
    """Reads 1 m forward a sweep from the last sweep it was given: a span of k sweeps is k m. It
    refuses sweeps of fewer than 200 points (a method's own check) before changing its state."""

    name = "steady"

    def reset(self):
        self.last, self.priors, self.intervals = None, [], []

    def register(self, points, timer, prior=None, interval_s=0.1):
        if len(points) < 200:
            raise SweepUnusable(f"only {len(points)} points")
        index = int(points[0, 3])
        previous, self.last = self.last, index
        self.priors.append(prior)
        self.intervals.append(interval_s)
        if previous is None:
            return None
        return g.make_pose(np.eye(3), [float(index - previous), 0, 0])


def test_an_unusable_sweep_is_one_fallback_and_the_next_spans_it(rng, caplog):
    """Sweeps 2 (10 points: the pipeline's floor) and 4 (150: the method's own check) are skipped:
    one warning and one fallback each, and the sweep after each is registered from the sweep
    before it, its motion the span less the fallback's. The trajectory is 1 m a sweep throughout."""
    sweeps = []
    for i, n in enumerate([500, 500, 10, 500, 150, 500, 500]):
        cloud = rng.normal(size=(n, 4)).astype(np.float32)
        cloud[:, 3] = i  # the sweep's index, read by SteadyMethod
        sweeps.append(cloud)
    method = SteadyMethod()
    with caplog.at_level(logging.WARNING, logger="selfvoxelo"):
        result = OdometryPipeline(FakeSequence(sweeps), method, progress=False).run()
    assert [f for f, _ in result.fallbacks] == [2, 4]
    assert "only 10 points in the sweep (need 100)" in caplog.text and "only 150 points" in caplog.text
    assert len([r for r in caplog.records if r.levelno == logging.WARNING]) == 2
    assert np.allclose(result.poses[:, 0, 3], np.arange(7.0))
    step = g.make_pose(np.eye(3), [1.0, 0, 0])
    assert np.allclose(method.priors[2], step @ step) and np.isclose(method.intervals[2], 0.2)


@pytest.mark.parametrize(
    "method",
    ["net", "net+mapping", "cv+mapping", "icp-po2po", "icp-po2pl", "gicp", "kiss-icp", "genz-icp", MAD_ICP]
    + WRITTEN_HERE,
)
def test_a_near_empty_sweep_is_one_fallback_in_every_method(kitti_sweeps, method, caplog, capfd):
    """A 40-point sweep in the middle of 07: one fallback, one warning and no third-party message;
    the sweep after it is registered from the sweep before. Where a method reads 07's steps well,
    the drive ends where it does without the fault: within 2 cm (the fallback's constant velocity
    is close on a slow drive), 5 cm for the network alone, which reads a two-sweep span less well;
    counting the span whole would put the end a step (13 cm) further. ICP from the identity and
    KISS-ICP read a fraction of each step that changes with the span, so they are not compared."""
    real = open_dataset(kitti_sweeps, "07")
    sweeps = [real[i] for i in range(5)]
    whole = OdometryPipeline(FakeSequence(sweeps), make_method(method), progress=False).run()
    sweeps[2] = sweeps[2][:40]
    capfd.readouterr()
    with caplog.at_level(logging.WARNING, logger="selfvoxelo"):
        result = OdometryPipeline(FakeSequence(sweeps), make_method(method), progress=False).run()
    assert [f for f, _ in result.fallbacks] == [2]
    assert len([r for r in caplog.records if r.levelno == logging.WARNING]) == 1
    assert "only 40 points in the sweep" in caplog.text
    assert "too small" not in capfd.readouterr().err
    bound = {"net": 0.05, "net+mapping": 0.02, "cv+mapping": 0.02, "gicp": 0.02}.get(method)
    if bound is not None:
        assert np.linalg.norm(result.poses[-1][:3, 3] - whole.poses[-1][:3, 3]) < bound


def metre_patch(sweep: np.ndarray, count: int = 500) -> np.ndarray:
    """`count` points from within 1 m of the sweep's first point, repeated as needed."""
    patch = sweep[np.linalg.norm(sweep[:, :3] - sweep[0, :3], axis=1) < 1.0]
    return np.repeat(patch, count // len(patch) + 1, axis=0)[:count]


def test_a_sweep_that_fails_the_methods_own_check_is_one_fallback(kitti_sweeps, caplog):
    """500 points in a 1 m patch pass the pipeline's floor; GICP's downsampling refuses them, and
    the next sweep still registers (from the sweep before)."""
    real = open_dataset(kitti_sweeps, "07")
    sweeps = [real[i] for i in range(5)]
    sweeps[2] = metre_patch(sweeps[2])
    with caplog.at_level(logging.WARNING, logger="selfvoxelo"):
        result = OdometryPipeline(FakeSequence(sweeps), make_method("gicp"), progress=False).run()
    assert [f for f, _ in result.fallbacks] == [2]
    assert "points after 0.25 m downsampling" in caplog.text
    assert np.all(np.isfinite(result.poses))


def test_unknown_method_and_bad_init():
    with pytest.raises(ConfigError, match="unknown method 'nope'; available: .*gicp"):
        make_method("nope")
    with pytest.raises(
        ConfigError, match="method gicp: option init: Input should be 'identity' or 'constant-velocity'"
    ):
        make_method("gicp", {"init": "magic"})
    with pytest.raises(ConfigError, match="method gicp: unknown option 'neighbours' \\(its options: downsampling_m, "):
        make_method("gicp", {"neighbours": 20})
    assert set(CLASSIC) <= set(available_methods())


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


def map_bound(root) -> float:
    """The back end's per-frame bound on 07 (m): 1 cm on real KITTI, 1.5 cm on the simulated sample."""
    return 0.01 if is_real(root) else 0.015


def test_net_and_mapping_on_07_with_the_shipped_model(kitti_sweeps):
    """net+mapping refines the shipped model's motions to under a centimetre per frame on real
    KITTI (though the model was trained on simulated towns only), 1.5 cm on the simulated sample
    (its per-laser errors and rough ground put its first frames 1.1-1.4 cm off); net alone is
    reported, not bounded."""
    seq = open_dataset(kitti_sweeps, "07")
    result = OdometryPipeline(seq, make_method("net+mapping"), progress=False).run()
    t_err, r_err = per_frame_errors(result)
    assert np.all(t_err < map_bound(kitti_sweeps)), t_err
    assert np.all(r_err < 0.1), r_err
    timing = result.timer.summary("cpu", 2)["ms_per_frame"]
    assert timing["mapping"] > 0 and timing["features"] > 0
    net_only = OdometryPipeline(seq, make_method("net"), progress=False).run()
    assert np.all(np.isfinite(net_only.poses))


def test_the_map_started_from_the_last_motion_on_07(kitti_sweeps):
    """cv+mapping is net+mapping's back end with the last refined motion as its initial guess (the
    identity first, about 10 cm short of these slow sweeps' first step): it needs no network, and
    on these five sweeps its map is as close to the truth as the network's."""
    seq = open_dataset(kitti_sweeps, "07")
    method = make_method("cv+mapping")
    result = OdometryPipeline(seq, method, progress=False).run()
    t_err, r_err = per_frame_errors(result)
    assert np.all(t_err < map_bound(kitti_sweeps)) and np.all(r_err < 0.1), (t_err, r_err)
    assert method.untrusted == 0
    timing = result.timer.summary("cpu", 2)["ms_per_frame"]
    assert timing["mapping"] > 0 and timing["features"] == 0
    assert method.settings()["initial_guess"] == {"method": "constant-velocity"}


def test_mapping_starts_from_one_plain_reading_of_the_same_weights(kitti_sweeps):
    """net+mapping's network reads each pair once (one pass, not mirrored nor backwards), with the
    weights of the checkpoint, which `net` reads as the checkpoint says; its motions are those of
    that plain reading, and an option gives it the checkpoint's own reading instead."""
    from selfvoxelo.odometry.timing import StageTimer

    mapping, net = make_method("net+mapping"), make_method("net")
    assert net.predictor.settings.refine_passes == 3 and net.predictor.settings.mirror_average
    guess = mapping.guess.predictor.settings
    assert guess.refine_passes == 1 and not guess.mirror_average and not guess.reverse_average
    assert guess.max_voxels == net.predictor.settings.max_voxels == 24000  # the checkpoint's cap
    prev, curr = (open_dataset(kitti_sweeps, "07")[i] for i in (0, 1))
    plain = make_method("net", {"refine_passes": 1, "mirror_average": False, "reverse_average": False})
    guessed, _, _ = mapping.guess.pair_motion(prev, curr, StageTimer())
    expected, _, _ = plain.pair_motion(prev, curr, StageTimer())
    full, _, _ = net.pair_motion(prev, curr, StageTimer())
    assert np.allclose(guessed, expected, atol=1e-9)
    assert not np.allclose(guessed, full, atol=1e-6)
    own = make_method("net+mapping", {"refine_passes": None, "mirror_average": None, "reverse_average": None})
    assert own.guess.predictor.settings == net.predictor.settings


def test_net_makes_the_configured_refinement_passes(kitti_sweeps):
    """With refine_passes 2 the pipeline's net gives the motions of the predictor (which makes the
    passes without the pipeline's timing), and not those of one pass."""
    seq = open_dataset(kitti_sweeps, "07")
    sweeps = [seq[i] for i in range(3)]
    motions = {}
    for passes in (1, 2):
        method = make_method("net", {"refine_passes": passes})
        result = OdometryPipeline(seq, method, range(3), progress=False).run()
        motions[passes] = g.relative_poses(result.poses)
        for i in (1, 2):
            R, t = method.predictor.predict(sweeps[i - 1], sweeps[i])
            assert np.allclose(motions[passes][i - 1], g.inverse_pose(g.make_pose(R, t)), atol=1e-5)
        assert result.timer.summary("cpu", 2)["ms_per_frame"]["features"] > 0
    assert not np.allclose(motions[1], motions[2], atol=1e-4)


def test_net_without_a_shipped_model_or_with_a_missing_checkpoint(monkeypatch):
    from selfvoxelo import zoo

    monkeypatch.setattr(zoo, "SHIPPED_MODEL", "missing.pt")
    with pytest.raises(ConfigError, match="the shipped model missing.pt is missing from this install"):
        make_method("net")
    with pytest.raises(DataError, match="nope.pt: no such checkpoint file"):
        make_method("net", {"checkpoint": "nope.pt"})


def test_simulated_sequence_every_method(sim_root, tmp_path):
    """Every method, the network ones included, runs on 30 sweeps of a simulated sequence and
    writes files the evaluator reads."""
    for method in CLASSIC + ["net", "net+mapping", "cv+mapping"]:
        seq = open_dataset(sim_root, "00")
        result = OdometryPipeline(seq, make_method(method), parse_frames("0:30", len(seq)), progress=False).run()
        write_results(tmp_path / method, result)
        assert json.loads((tmp_path / method / "metrics.json").read_text())["sequences"]["00"]["frames"] == 30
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


def scripted_mapping(motions, **options):
    """The scan-to-map back end started from scripted motions (as net+mapping from its network)."""
    from selfvoxelo.odometry.mapping import ScanToMap, ScanToMapOptions

    method = ScanToMap(ScriptedMotions(motions), ScanToMapOptions(**options), Runtime())
    method.name = "net+mapping"
    return method


def test_mapping_keeps_the_prediction_when_registration_is_not_trusted(kitti_sweeps, caplog):
    """A registration that lands far from the prediction (here: the truth, 0.8 m away from a wrong
    guess) with no trusted motion before it to agree with, or that has too few inliers, is not
    trusted: the frame keeps the network's motion, with a warning, the map restarts there, and the
    next frames are refined again. Where the last frame's trusted motion agrees with the
    registration (constant velocity), it vouches for it instead."""
    seq = open_dataset(kitti_sweeps, "07")
    truth = g.relative_poses(seq.poses)
    for wrong_frame in (0, 1):  # the first motion has no trusted one before it; the second has
        wrong = truth.copy()
        wrong[wrong_frame, 0, 3] += 0.8
        method = scripted_mapping(list(wrong), max_disagreement_mps=5.0)
        with caplog.at_level(logging.WARNING, logger="selfvoxelo"):
            result = OdometryPipeline(seq, method, progress=False).run()
        motions = g.relative_poses(result.poses)
        if wrong_frame == 0:
            assert np.allclose(motions[0], wrong[0], atol=1e-5)  # kept (to rounding), not replaced by the registration
            assert method.untrusted == 1 and method.trusted_by_last_motion == 0 and "not trusted" in caplog.text
        else:
            assert method.untrusted == 0 and method.trusted_by_last_motion == 1
        for k in (1, 2, 3) if wrong_frame == 0 else range(4):  # within the ground truth's own 1-2 cm here
            assert np.linalg.norm(motions[k, :3, 3] - truth[k, :3, 3]) < 0.02, k
    starved = scripted_mapping(list(truth), min_inliers=10**9)
    OdometryPipeline(seq, starved, progress=False).run()
    assert starved.untrusted == 4


def test_the_maps_bounds_are_rates_over_the_time_between_sweeps(kitti_sweeps):
    """The bound on how far a registration may move from its initial guess is a speed: 5 m/s refuses a
    guess 0.8 m off 0.1 s after the sweep before, and trusts the registration from it when the
    same sweeps are stamped 0.2 s apart (1 m)."""
    truth = g.relative_poses(open_dataset(kitti_sweeps, "07").poses)
    wrong = truth.copy()
    wrong[0, 0, 3] += 0.8
    untrusted = {}
    for interval in (0.1, 0.2):
        seq = open_dataset(kitti_sweeps, "07")
        seq.timestamps = np.arange(len(seq)) * interval
        method = scripted_mapping(list(wrong), max_disagreement_mps=5.0)
        result = OdometryPipeline(seq, method, progress=False).run()
        untrusted[interval] = method.untrusted
    assert untrusted == {0.1: 1, 0.2: 0}
    assert np.linalg.norm(g.relative_poses(result.poses)[0, :3, 3] - truth[0, :3, 3]) < 0.02


# The back end's rescues, one at a time: a second start from the last motion, a retry from the coarse map.
ONLY_FROM_THE_GUESS = {"second_start_m": float("inf"), "second_start_deg": float("inf")}


@pytest.mark.parametrize(
    "guess_inliers, last_inliers, margin, kept",
    [
        (1000, 985, 0.02, "last motion"),  # within 2 % of the 1000-point sweep: a tie, which the last motion takes
        (1000, 975, 0.02, "guess"),  # the guess.s fit keeps 2.5 % more: it wins
        (900, 950, 0.02, "last motion"),
        (1000, 985, 0.0, "guess"),  # no margin: plain "more inliers"
    ],
)
def test_two_starts_ties_go_to_the_last_motion(monkeypatch, guess_inliers, last_inliers, margin, kept):
    """Of the fits from the guess and from the last motion, the one with more inliers is kept, and
    one within `last_motion_margin` of the sweep's points counts as a tie, which the last motion
    takes: on a road that looks the same a few metres on, a fit short of the motion keeps a few
    more inliers by chance (docs/findings.md). The fits here are scripted by their start."""
    import small_gicp

    from selfvoxelo.odometry import mapping

    guess_start, last_start = np.eye(4), g.make_pose(np.eye(3), [2.0, 0, 0])

    class Fit:
        def __init__(self, start):
            self.T_target_source = start
            self.num_inliers = guess_inliers if start[0, 3] == 0 else last_inliers
            self.converged = True

    monkeypatch.setattr(mapping.small_gicp, "align", lambda target, source, start, **options: Fit(start))
    method = mapping.ConstantVelocityWithMapping(mapping.ScanToMapOptions(last_motion_margin=margin))
    cloud = small_gicp.PointCloud(np.zeros((1000, 3)))
    fit = method._align(cloud, [guess_start, last_start], 0.1)
    assert fit.T_target_source is (last_start if kept == "last motion" else guess_start)
    assert method.also_from_last_motion == 1 and method.also_from_last_motion_kept == int(kept == "last motion")
    assert method.retried == 0  # both fits converged with most of the sweep: no coarse retry


@pytest.mark.parametrize(
    "case, last_step, guess_moves, last_inliers, network_wins",
    [
        ("both stuck", 0.3, 0.0, 1050, True),  # the map favours the sweep it was built from by 5 %
        ("the fits met", 0.3, -1.6, 1050, False),  # they found one place: inliers decide
        ("inliers far apart", 0.3, 0.0, 1150, False),  # 12.5 % more: beyond the 10 % margin
        ("last motion beyond reach", 3.5, 0.0, 1050, False),
    ],
)
def test_stuck_fits_go_to_the_speed_the_network_reads(
    monkeypatch, case, last_step, guess_moves, last_inliers, network_wins
):
    """Along a bare road a fit stays where it starts, and the one from the last motion keeps a few
    more inliers: the speed filter hands such a tie to the fit nearer to the speed the network has
    read, where the map did not choose (the fits end about as far apart as they started) and the
    step is one the network can read. The network read 2 m a step for ten frames; the fits are
    scripted by their start."""
    import small_gicp

    from selfvoxelo.odometry import mapping

    method = make_method("net+mapping")
    for _ in range(10):
        method._guessed(g.make_pose(np.eye(3), [2.0, 0, 0]), 0.1)
    guess_start, last_start = (g.make_pose(np.eye(3), [x, 0, 0]) for x in (2.0, last_step))

    class Fit:
        def __init__(self, start):
            from_guess = start[0, 3] == 2.0
            self.T_target_source = g.make_pose(np.eye(3), [start[0, 3] + (guess_moves if from_guess else 0), 0, 0])
            self.num_inliers = 1000 if from_guess else last_inliers
            self.converged = True

    monkeypatch.setattr(mapping.small_gicp, "align", lambda target, source, start, **options: Fit(start))
    fit = method._align(small_gicp.PointCloud(np.zeros((1200, 3))), [guess_start, last_start], 0.1)
    assert bool(fit.T_target_source[0, 3] == 2.0) is network_wins, case
    assert method.ties_to_filter_network == int(network_wins)


@pytest.mark.parametrize("guess_step, kept", [(3.0, 12.0), (11.0, 11.0)])
def test_beyond_the_networks_reach_its_fit_must_be_drivable(monkeypatch, guess_step, kept):
    """At 2 Hz a highway step of 12 m is beyond what the network reads: it reads 3 m, and along
    the barriers its fit there keeps more inliers. A fit 9 m from the last motion's start needs
    36 m/s^2, over the 10 allowed, so the last motion's fit wins; one 1 m from it wins by its
    inliers."""
    import small_gicp

    from selfvoxelo.odometry import mapping

    method = make_method("net+mapping")
    method._guessed(g.make_pose(np.eye(3), [guess_step, 0, 0]), 0.5)
    method._last_trusted = g.make_pose(np.eye(3), [12.0, 0, 0])

    class Fit:
        def __init__(self, start):
            self.T_target_source = start
            self.num_inliers = 1000 if start[0, 3] == 12.0 else 1150
            self.converged = True

    monkeypatch.setattr(mapping.small_gicp, "align", lambda target, source, start, **options: Fit(start))
    starts = [g.make_pose(np.eye(3), [x, 0, 0]) for x in (guess_step, 12.0)]
    fit = method._align(small_gicp.PointCloud(np.zeros((1200, 3))), starts, 0.5)
    assert fit.T_target_source[0, 3] == kept


@pytest.mark.parametrize("ties, kept", [("speed-filter", 2.0), ("last-motion", 0.0)])
def test_a_coarse_retry_out_of_the_speed_the_network_reads_is_refused(monkeypatch, ties, kept):
    """A doubtful fit is tried again from the coarse map, whose 4 m voxels favour the sweep the map
    was built from: here the retry lands at standstill with more inliers. The speed filter, which
    has read 2 m a step, refuses it; without the filter it is kept."""
    import small_gicp

    from selfvoxelo.odometry import mapping

    method = make_method("net+mapping", {"ties": ties})
    for _ in range(10):
        method._guessed(g.make_pose(np.eye(3), [2.0, 0, 0]), 0.1)

    class Fit:
        def __init__(self, x):
            self.T_target_source = g.make_pose(np.eye(3), [x, 0, 0])
            self.num_inliers = 900 if x == 2.0 else 1000  # 900 of 1200: doubtful, retried
            self.converged = True

    def align(target, source, start, **options):
        return Fit(0.0 if target is method.coarse_map else start[0, 3])

    monkeypatch.setattr(mapping.small_gicp, "align", align)
    fit = method._align(small_gicp.PointCloud(np.zeros((1200, 3))), [g.make_pose(np.eye(3), [2.0, 0, 0])], 0.1)
    assert method.retried == 1 and fit.T_target_source[0, 3] == kept


@pytest.mark.parametrize("rescue", ["coarse map", "last motion"])
def test_a_guess_beyond_the_maps_reach_is_rescued(kitti_sweeps, tmp_path, rescue):
    """A guess 3 m off is beyond the reach of the map's 1 m voxels: registered from it alone, 07's
    last sweep stays metres off. The back end registers from the last motion too when
    the guess is far from it, and keeps the fit with more inliers; and a fit with few inliers is
    tried again from an alignment to its coarse map (4 m voxels). Either finds the truth, and
    the frames guessed well pay for neither."""
    seq = open_dataset(kitti_sweeps, "07")
    truth = g.relative_poses(seq.poses)
    wrong = truth.copy()
    wrong[3, 0, 3] += 3.0
    neither = {"coarse_voxel_m": 0.0, **ONLY_FROM_THE_GUESS}
    one = {"coarse_voxel_m": 4.0, **ONLY_FROM_THE_GUESS} if rescue == "coarse map" else {"coarse_voxel_m": 0.0}
    errors = {}
    for name, options in (("neither", neither), ("one", one)):
        method = scripted_mapping(list(wrong), **options)
        result = OdometryPipeline(seq, method, progress=False).run()
        errors[name], _ = per_frame_errors(result)
    assert errors["neither"][3] > 1.0  # stuck near the guess
    assert np.all(errors["one"] < 0.02), errors["one"]
    if rescue == "coarse map":
        assert method.retried == 1 and method.retries_kept == 1 and method.also_from_last_motion == 0
    else:
        assert method.also_from_last_motion == 1 and method.also_from_last_motion_kept == 1 and method.retried == 0
    write_results(tmp_path, result)  # the counts reach timing.json
    counts = json.loads((tmp_path / "timing.json").read_text())["counts"]
    assert counts == method.counts() and counts["untrusted"] == 0
    OdometryPipeline(seq, method, progress=False).run()
    assert method.counts() == counts  # per run: a reset starts them again


@pytest.mark.parametrize("method", ["net+mapping", "cv+mapping"])
def test_the_map_at_a_third_of_kittis_rate(kitti_sweeps, method):
    """Every third sweep of 00 (3.3 Hz: steps of 1.8-2.4 m, beyond the map's 1 m voxels from the
    identity, where cv+mapping starts) registers within 3 cm and 0.1 deg of a pairwise GICP of the
    raw sweeps started from the ground truth. Real KITTI's ground truth is 20-50 cm off these
    steps, and GICP and point-to-plane ICP from it differ by up to 2 cm."""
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
        assert 1.5 < g.translation_norm(motions[k]) < 2.5
    assert not result.fallbacks


def test_the_network_when_needed_reads_the_first_pair_only_on_slow_sweeps(kitti_sweeps):
    """With `network: when-needed`, net+mapping registers from the last motion and has the network
    read the pair only where there is no trusted last motion, or the fit from it is doubtful or
    moved far from its start. On 07's five slow sweeps it reads the first pair alone, keeps the
    last motion's fit there (the same fit, a tie), and the trajectory is cv+mapping's (to
    small_gicp's threads' summing order)."""
    seq = open_dataset(kitti_sweeps, "07")
    when_needed = make_method("net+mapping", {"network": "when-needed"})
    alone = OdometryPipeline(seq, make_method("cv+mapping"), progress=False).run()
    helped = OdometryPipeline(seq, when_needed, progress=False).run()
    assert when_needed.network_read == 1 and when_needed.network_kept == 0
    assert np.allclose(helped.poses, alone.poses, atol=1e-9)
    assert when_needed.settings()["initial_guess"] == {"method": "constant-velocity"}
    assert when_needed.counts()["network_read"] == 1


def test_the_network_when_needed_rescues_steps_beyond_the_maps_reach(sim_kitti):
    """Every fifth sweep of the simulated 00 (steps of 3-4 m) without the coarse retry: from the
    last motion (the identity first) the fits stay 1.8 m short, with a quarter of the sweep off
    the map. With `network: when-needed` the network reads those pairs (here an oracle that
    returns the ground truth) and the fits from its motions are kept, within centimetres."""
    seq = open_dataset(sim_kitti, "00")
    frames = parse_frames("::5", len(seq))
    truth = g.relative_poses(seq.poses[frames.start : frames.stop : frames.step])
    sweeps = [seq[i] for i in frames]

    def oracle(previous, current, timer):
        k = next(i for i, sweep in enumerate(sweeps) if np.array_equal(sweep[:, :3], current[:, :3]))
        return truth[k - 1], None, None

    no_retry = {"coarse_voxel_m": 0.0}
    cv = OdometryPipeline(seq, make_method("cv+mapping", no_retry), frames, progress=False).run()
    when_needed = make_method("net+mapping", {"network": "when-needed", **no_retry})
    when_needed.network.pair_motion = oracle
    helped = OdometryPipeline(seq, when_needed, frames, progress=False).run()
    cv_error, _ = per_frame_errors(cv)
    helped_error, _ = per_frame_errors(helped)
    assert np.all(cv_error > 1.0), cv_error
    assert np.all(helped_error < 0.05), helped_error
    assert when_needed.network_read >= 1 and when_needed.network_kept >= 1


def test_the_network_when_needed_keeps_no_fit_that_needs_an_impossible_acceleration():
    """A fit d metres from the last motion's start after t seconds changes the speed at d / t^2:
    with 20 m/s^2 allowed, more than 5 m after 0.5 s or 0.2 m after 0.1 s is implausible. The
    network's fit that needs that is not kept, even with more inliers, unless the last motion's fit
    needs as much; without a trusted last motion nothing is implausible."""
    from types import SimpleNamespace

    from selfvoxelo.odometry.timing import StageTimer

    def fit(metres_ahead, inliers):
        pose = np.eye(4)
        pose[0, 3] = metres_ahead
        return SimpleNamespace(T_target_source=pose, num_inliers=inliers, converged=True)

    method = make_method("net+mapping", {"network": "when-needed", "max_acceleration_mps2": 20.0})
    start = np.eye(4)
    assert not method._implausible(fit(3.0, 1000), start, 0.5)  # no trusted last motion yet
    method._last_trusted = np.eye(4)
    assert method._implausible(fit(5.1, 1000), start, 0.5) and not method._implausible(fit(4.9, 1000), start, 0.5)
    assert method._implausible(fit(0.3, 1000), start, 0.1) and not method._implausible(fit(0.1, 1000), start, 0.1)

    cloud = SimpleNamespace(size=lambda: 1000)
    method._previous_points = np.zeros((5, 4), np.float32)
    method.network.pair_motion = lambda previous, current, timer: (np.eye(4), None, None)
    for network_fit, last_fit, kept in [(8.0, 0.5, False), (8.0, 6.0, True), (1.0, 0.5, True)]:
        method._align = lambda cloud, starts, interval_s, f=network_fit: fit(f, 900)
        doubtful = fit(last_fit, 500)  # a doubtful fit from the last motion: the network is read
        chosen, _ = method._second_opinion(cloud, None, doubtful, start, 0.5, StageTimer())
        assert (chosen is not doubtful) == kept, (network_fit, last_fit)


def test_mapping_starts_from_a_rigid_guess_whatever_its_guess(kitti_sweeps):
    """small_gicp keeps the non-rigid part of its initial guess, so a guess that is not quite a
    rotation (a float32 one, or the last motion repeated: cv+mapping) would pass it on to every
    later pose. The back end makes the guess rigid, and every refined pose stays so."""
    seq = open_dataset(kitti_sweeps, "07")
    skewed = g.relative_poses(seq.poses).copy()
    skewed[:, :3, :3] *= 1.001  # a rotation scaled by 1.001: no rigid motion
    method = scripted_mapping(list(skewed))
    result = OdometryPipeline(seq, method, progress=False).run()
    R = result.poses[:, :3, :3]
    assert np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max() < 1e-9
    t_err, _ = per_frame_errors(result)
    assert np.all(t_err < map_bound(kitti_sweeps)), t_err


def test_mapping_after_a_pipeline_fallback(kitti_sweeps):
    """After a frame the pipeline replaced by constant velocity, the map holds no sweep at a refused
    pose, and a network that lost its previous sweep still gets the map's refinement, started from
    the prior. Every sweep is a keyframe here (keyframe_m 1 cm), so a misplaced one would be in
    the map the next frame registers to."""
    seq = open_dataset(kitti_sweeps, "07")
    truth = g.relative_poses(seq.poses)
    # Frame 2: the network fails; frame 3: it has no previous sweep (None), as NetworkOdometry does.
    method = scripted_mapping([truth[0], RegistrationFailed("too few voxels"), None, truth[3]], keyframe_m=0.01)
    result = OdometryPipeline(seq, method, progress=False).run()
    assert [index for index, _ in result.fallbacks] == [2]  # frame 3 registered, started from the prior
    refined = g.inverse_pose(result.poses[1]) @ result.poses[3]  # to the map, whatever frame 2's error
    assert np.linalg.norm(refined[:3, 3] - (truth[1] @ truth[2])[:3, 3]) < 0.02
    # Frame 2: a 5 m jump, which the pipeline's guard refuses (over 4 m) after the registration
    # kept or refined it: that sweep must not stay in the map at that pose, or frame 3 would
    # register to it and be refused too. (Without the back end's rescues, which would find the truth.)
    jump = truth.copy()
    jump[1, 0, 3] += 5.0
    untrusted = []
    for frames in (range(3), range(5)):
        method = scripted_mapping(list(jump), keyframe_m=0.01, coarse_voxel_m=0.0, **ONLY_FROM_THE_GUESS)
        result = OdometryPipeline(seq, method, frames, progress=False).run()
        untrusted.append(method.untrusted)
    assert [index for index, _ in result.fallbacks] == [2]
    assert untrusted[1] == untrusted[0]  # none after the jump
    motions = g.relative_poses(result.poses)
    for k in (2, 3):
        assert np.linalg.norm(motions[k, :3, 3] - truth[k, :3, 3]) < 0.02, k


def test_device_names_are_checked_in_one_line():

    from selfvoxelo.devices import torch_device

    assert torch_device("cpu") == torch.device("cpu")
    with pytest.raises(ConfigError, match="--device gpu: not a device"):
        torch_device("gpu")
    with pytest.raises(ConfigError, match="--device meta: selfvoxelo runs on cpu or cuda"):
        torch_device("meta")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="--device cuda:0: no CUDA device is available"):
            torch_device("cuda:0")


@pytest.fixture(scope="module")
def raw_town(tmp_path_factory):
    """A raw simulated urban drive (skewed sweeps with point times), 130 frames."""
    from selfvoxelo.simulation import SimulationConfig, write_sequence

    root = tmp_path_factory.mktemp("raw")
    write_sequence(root, "00", 130, 7, SimulationConfig(profile="urban"))
    return root


def test_raw_sweeps_are_deskewed_and_the_back_end_gains(raw_town, sim_root):
    """On raw sweeps the pipeline deskews for the back end (a `deskew` stage), and the back end
    drifts less with it: over the 65 m of a drive from rest, its end is under half as far from
    the ground truth's. Compensated sweeps (the KITTI-like sample) and `deskew=false` are left as
    they are."""
    seq = open_dataset(raw_town, "00")
    assert seq.raw_sweeps and not open_dataset(sim_root, "00").raw_sweeps
    end_error = {}
    for deskew in (True, False):
        result = OdometryPipeline(seq, make_method("cv+mapping", {"deskew": deskew}), progress=False).run()
        stages = result.timer.summary("cpu", 2)["ms_per_frame"]
        assert (stages.get("deskew", 0.0) > 0) == deskew
        end_error[deskew] = float(np.linalg.norm((g.inverse_pose(result.ground_truth[-1]) @ result.poses[-1])[:3, 3]))
    assert np.linalg.norm(np.diff(seq.poses[:, :3, 3], axis=0), axis=1).sum() > 50
    assert end_error[True] < 0.5 * end_error[False], end_error
    result = OdometryPipeline(
        open_dataset(sim_root, "00"), make_method("cv+mapping"), range(0, 5), progress=False
    ).run()
    assert result.timer.summary("cpu", 2)["ms_per_frame"].get("deskew", 0.0) == 0


@pytest.mark.parametrize("method", ["kiss-icp", "genz-icp"])
def test_the_peers_get_the_point_times_of_raw_sweeps(raw_town, monkeypatch, method):
    """KISS-ICP and GenZ-ICP deskew raw sweeps themselves, from times in [0, 1] of the revolution."""
    if method == "kiss-icp":
        from kiss_icp.kiss_icp import KissICP as Peer
    else:
        from genz_icp.genz_icp import GenZICP as Peer

    seen = []
    original = Peer.register_frame
    monkeypatch.setattr(Peer, "register_frame", lambda self, f, t: (seen.append(t), original(self, f, t))[1])
    OdometryPipeline(open_dataset(raw_town, "00"), make_method(method), range(100, 103), progress=False).run()
    assert len(seen) == 3 and all(len(t) > 1000 and 0 <= t.min() and t.max() <= 1 for t in seen)
    seen.clear()
    unskewed = make_method(method, {"deskew": False})
    OdometryPipeline(open_dataset(raw_town, "00"), unskewed, range(100, 103), progress=False).run()
    assert all(len(t) == 0 for t in seen)


def test_the_paper_layout_averages_training_and_test_sequences(kitti_sweeps, tmp_path):
    """Table 1's columns: the training sequences' mean, each test sequence, the test mean."""
    from selfvoxelo.odometry.benchmark import PaperSplit, format_benchmark, span_label

    timing = {"frames": 10, "median_total_ms": 5.0, "ms_per_frame": {}, "points_per_sweep": 100.0}
    timing |= {"fallback_frames": [], "device": "cpu", "threads": 2}
    figures = {"00": (2.0, 1.0), "01": (4.0, 3.0), "07": (1.0, 0.5), "08": (3.0, 1.5)}
    sequences = {s: {"t_rel": t, "r_rel": r, "segments": 5, "ate": 1.0, "rpe_m": 0.1} for s, (t, r) in figures.items()}
    results = {"m": {"sequences": sequences, "timing": {s: timing for s in figures}}}
    table = format_benchmark(results, list(figures), PaperSplit(("00", "01"), ("07", "08")))
    assert "| method | 00-01 (train) t_rel | 00-01 (train) r_rel | 07 t_rel | 07 r_rel | 08 t_rel |" in table
    assert "| m | 3.00 | 2.00 | 1.00 | 0.50 | 3.00 | 1.50 | 2.00 | 1.00 |" in table
    assert span_label(("00", "01", "02", "03", "04", "05", "06")) == "00-06" and span_label(("00", "02")) == "00,02"
    args = ["benchmark", "--data", str(kitti_sweeps), "--methods", "zero-motion", "--quiet", "--out", str(tmp_path)]
    out = run_cli(*args, "--layout", "paper", "--train-sequences", "00", "--test-sequences", "07")
    assert out.returncode == 0, out.stderr
    assert "| 00 (train) t_rel | 00 (train) r_rel | 07 t_rel | 07 r_rel | 07 (test) t_rel |" in out.stdout
    out = run_cli(*args, "--layout", "paper", "--sequences", "07", "--overwrite")
    assert out.returncode == 2 and "leave out --sequences" in out.stderr


@pytest.mark.skipif(not installed("mad_icp"), reason="MAD-ICP is not installed: make mad-icp")
def test_mad_icp_on_07_with_its_authors_parameters(kitti_sweeps):
    """MAD-ICP as its authors run KITTI: within 2 cm and 0.1 deg a frame of 07's ground truth
    (steps of 0.09-0.17 m; its first sweeps start its map, so a wrong frame convention would be
    off by a whole step)."""
    result = OdometryPipeline(open_dataset(kitti_sweeps, "07"), make_method("mad-icp"), progress=False).run()
    t_err, r_err = per_frame_errors(result)
    assert np.all(t_err < 0.02) and np.all(r_err < 0.1), (t_err, r_err)
    assert not result.fallbacks


def test_mad_icp_names_its_install_where_it_is_missing(monkeypatch):
    monkeypatch.setattr(extras, "installed", lambda module: False)
    with pytest.raises(extras.MissingExtra, match="method mad-icp needs the mad_icp package: make mad-icp"):
        make_method("mad-icp")
