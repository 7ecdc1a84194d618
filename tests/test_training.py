"""Training: resume reproduces the uninterrupted loss curve, ground truth is never read, two gloo
ranks stay identical, the trained net runs as odometry method `net`, and bad input gets one line."""

import csv
import errno
import math
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import REPO

from selfvoxelo.config import load_config
from selfvoxelo.errors import ConfigError, DataError, SelfVoxeLOError
from selfvoxelo.model.checkpoint import load_checkpoint, load_model, set_inference
from selfvoxelo.training import Trainer
from selfvoxelo.training import budget as budget_module
from selfvoxelo.training import nonfinite as nonfinite_module
from selfvoxelo.training import trainer as trainer_module
from selfvoxelo.training import validation as validation_module
from selfvoxelo.training.weight_average import WeightAverage

TEST_CONFIG = """\
base: small
name: test-small
train:
  batch_size: 1
  checkpoint_every: 1
  validate_every: 0
  workers: {workers}
  validation_frames: 5
  ema_decay: {ema_decay}
"""


def linked_root(source: Path, root: Path, poses: bool = True) -> Path:
    """Sequence 00 of the data root `source` in a fresh `root`, its sweeps linked, with or without its poses."""
    seq = root / "sequences" / "00"
    seq.mkdir(parents=True)
    (seq / "velodyne").symlink_to(source / "sequences" / "00" / "velodyne")
    for name in ("calib.txt", "times.txt"):
        shutil.copy(source / "sequences" / "00" / name, seq / name)
    if poses:
        (root / "poses").mkdir()
        shutil.copy(source / "poses" / "00.txt", root / "poses" / "00.txt")
    return root


@pytest.fixture(scope="module")
def kitti_copy(sim_kitti, tmp_path_factory):
    """Sequence 00 of the simulated sample (11 sweeps at speed) in a fresh root we may delete poses from."""
    return linked_root(sim_kitti, tmp_path_factory.mktemp("kitti"))


def without_poses(root: Path, dest: Path) -> Path:
    """A copy of a data root with its poses/ folder deleted."""
    shutil.copytree(root, dest, symlinks=True)
    shutil.rmtree(dest / "poses")
    return dest


def config_file(tmp_path, workers=0, ema_decay=0.0):
    path = tmp_path / "test-small.yaml"
    path.write_text(TEST_CONFIG.format(workers=workers, ema_decay=ema_decay))
    return load_config(path)


def losses(run: Path) -> list[dict]:
    with open(run / "log.csv") as f:
        return [
            {k: float(v) for k, v in row.items() if k in ("step", "total", "sr", "ra", "tr", "fs", "s_alpha", "s_beta")}
            for row in csv.DictReader(f)
        ]


def assert_same_curve(a: list[dict], b: list[dict]) -> None:
    # Equal to float32 noise: a CPU run is deterministic, but thread scheduling may reorder a reduction.
    assert len(a) == len(b)
    for row_a, row_b in zip(a, b):
        assert row_a.keys() == row_b.keys()
        for key in row_a:
            assert row_b[key] == pytest.approx(row_a[key], rel=1e-5, abs=1e-7), (row_a, row_b)


def test_resume_gives_the_same_loss_curve(kitti_copy, tmp_path, monkeypatch):
    config = config_file(tmp_path, workers=1, ema_decay=0.9)
    straight = Trainer(config, kitti_copy, ["00"], tmp_path / "straight", max_steps=4, progress=False).run()
    assert straight.steps == 4 and not straight.interrupted

    # Interrupt the second run with a real SIGINT after step 2, then resume it.
    original = trainer_module.TrainingLog.add

    def add_then_interrupt(self, state, *args):
        original(self, state, *args)
        if state["step"] == 2:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(trainer_module.TrainingLog, "add", add_then_interrupt)
    first = Trainer(config, kitti_copy, ["00"], tmp_path / "resumed", max_steps=4, progress=False).run()
    assert first.interrupted and first.steps == 2
    monkeypatch.setattr(trainer_module.TrainingLog, "add", original)
    second = Trainer(config, kitti_copy, ["00"], tmp_path / "resumed", max_steps=4, resume=True, progress=False).run()
    assert second.steps == 4
    a, b = losses(tmp_path / "straight"), losses(tmp_path / "resumed")
    assert [r["step"] for r in b] == [1, 2, 3, 4]
    assert_same_curve(a, b)
    # the uncertainty weights are logged: s starts at 0 and the optimiser moves it
    assert a[0]["s_alpha"] == a[0]["s_beta"] == 0.0
    assert a[-1]["s_alpha"] != 0.0 and a[-1]["s_beta"] != 0.0
    for name in ("last.pt", "best.pt"):
        assert (tmp_path / "resumed" / "checkpoints" / name).is_file()
    # the moving average of the weights resumes too, and odometry reads it unless told otherwise
    states = [load_checkpoint(tmp_path / run / "checkpoints" / "last.pt") for run in ("straight", "resumed")]
    assert states[1]["average"]["updates"] == 4
    for key, value in states[0]["average"]["weights"].items():
        torch.testing.assert_close(states[1]["average"]["weights"][key], value, rtol=1e-5, atol=1e-7)
    last = tmp_path / "straight" / "checkpoints" / "last.pt"
    read = load_model(last).state_dict()
    averaged = [
        k
        for k, v in states[0]["average"]["weights"].items()
        if v.is_floating_point() and not torch.equal(v, states[0]["model"][k])
    ]
    assert averaged and all(torch.equal(read[k], states[0]["average"]["weights"][k]) for k in averaged)
    set_inference(last, weights="last")
    assert all(torch.equal(load_model(last).state_dict()[k], states[0]["model"][k]) for k in averaged)
    assert (tmp_path / "resumed" / "config.yaml").read_text().startswith("name: test-small")
    assert any(p.name.startswith("events.out.tfevents") for p in (tmp_path / "resumed" / "tb").iterdir())


@pytest.fixture
def one_second_steps(monkeypatch):
    """A clock that moves 1 s each time the trainer reads it: a step then takes 1 s, whatever the
    machine; the budget times its rate from step 1 and first re-plans at step 4."""

    class Clock:
        now = 0.0

        def perf_counter(self):
            self.now += 1.0
            return self.now

    clock = Clock()
    monkeypatch.setattr(trainer_module, "time", clock)
    monkeypatch.setattr(validation_module, "time", clock)
    monkeypatch.setattr(budget_module, "TIMED_FROM", 1)
    monkeypatch.setattr(budget_module, "FIRST_PLAN", 4)


def test_a_time_budget_replans_the_schedule_from_the_runs_own_rate(kitti_copy, tmp_path, one_second_steps):
    # From step 1 (elapsed 2 s) to step 4 (5 s), 1 s a step, and 98 % of the 13 s left of an 18 s
    # budget: 16 steps. Its warm-up (pct_start 0.5) ends at step 7, which re-plans again
    # (7 + 98 % of 10 s: 16) and keeps the rate's peak there.
    config = config_file(tmp_path)
    config = config.model_copy(update={"train": config.train.model_copy(update={"pct_start": 0.5})})
    summary = Trainer(config, kitti_copy, ["00"], tmp_path / "run", minutes=18 / 60, progress=False).run()
    assert summary.steps == 16
    state = torch.load(tmp_path / "run" / "checkpoints" / "last.pt", map_location="cpu", weights_only=False)
    assert state["training"]["total_steps"] == 16 and state["scheduler"]["total_steps"] == 16
    with open(tmp_path / "run" / "log.csv") as f:
        rates = [float(row["lr"]) for row in csv.DictReader(f)]
    assert max(range(16), key=rates.__getitem__) + 1 == 7 and rates[6] == pytest.approx(config.train.lr, rel=1e-6)
    # the schedule ran to its end inside the budget (a row logs the rate set for the next step)
    assert rates[-2] < 1e-3 * config.train.lr


def test_a_machine_that_speeds_up_mid_run_gets_the_steps_its_budget_holds(
    kitti_copy, tmp_path, one_second_steps, monkeypatch, caplog
):
    # The run of the first budget test, on a clock whose steps take half a second from 9 s on: the
    # plan at the end of the warm-up (step 7, still 1 s a step) holds 16 steps; the plans within the
    # anneal see the faster rate and give the run more, without a jump in the rate.
    class SpeedingClock:
        now = 0.0

        def perf_counter(self):
            self.now += 1.0 if self.now < 9 else 0.5
            return self.now

    clock = SpeedingClock()
    monkeypatch.setattr(trainer_module, "time", clock)
    monkeypatch.setattr(validation_module, "time", clock)
    config = config_file(tmp_path)
    config = config.model_copy(update={"train": config.train.model_copy(update={"pct_start": 0.5})})
    with caplog.at_level("INFO", logger="selfvoxelo"):
        summary = Trainer(config, kitti_copy, ["00"], tmp_path / "run", minutes=18 / 60, progress=False).run()
    assert "step 7: 1.00 s a step, planning 16 steps" in caplog.text
    assert "0.50 s a step" in caplog.text and summary.steps > 16
    with open(tmp_path / "run" / "log.csv") as f:
        rates = [float(row["lr"]) for row in csv.DictReader(f)]
    # the schedule nearly ran out when the budget did (an epoch's start costs this clock a reading more)
    assert max(rates) == pytest.approx(config.train.lr, rel=1e-6) and rates[-2] < 0.05 * config.train.lr
    assert all(b <= a * (1 + 1e-9) for a, b in zip(rates[6:], rates[7:]))  # no jump up after the peak


def test_a_time_budget_capped_by_max_steps_says_so(kitti_copy, tmp_path, one_second_steps, caplog):
    config = config_file(tmp_path)
    # The plan of the test above (16 steps at step 4), with a config that allows 12.
    config = config.model_copy(update={"train": config.train.model_copy(update={"max_steps": 12, "pct_start": 0.5})})
    with caplog.at_level("WARNING", logger="selfvoxelo"):
        summary = Trainer(config, kitti_copy, ["00"], tmp_path / "run", minutes=18 / 60, progress=False).run()
    assert summary.steps == 12
    assert "the budget would hold 16 steps, but train.max_steps caps the run at 12" in caplog.text


def test_a_time_budget_leaves_room_for_validations(kitti_copy, tmp_path, one_second_steps, caplog):
    # A validation every 4 steps on a held-out copy of the sequence: one at the start times it, and
    # the plan at the end of the warm-up leaves the validations to come their time.
    config = config_file(tmp_path)
    config = config.model_copy(
        update={"train": config.train.model_copy(update={"pct_start": 0.5, "validate_every": 4})}
    )
    root = shutil.copytree(kitti_copy, tmp_path / "two", symlinks=True)
    shutil.copytree(root / "sequences" / "00", root / "sequences" / "01", symlinks=True)
    with caplog.at_level("INFO", logger="selfvoxelo"):
        Trainer(config, root, ["00"], tmp_path / "run", minutes=30 / 60, validation="1", progress=False).run()
    # on this clock a validation takes 1 s (its two readings); the plan's arithmetic is test_budget's
    assert "validation (start)" in caplog.text
    assert "step 12: 1.25 s a step and 1.0 s a validation, planning 18 steps" in caplog.text


def test_ground_truth_is_never_read(kitti_copy, tmp_path):
    config = config_file(tmp_path)
    with_poses = Trainer(config, kitti_copy, ["00"], tmp_path / "with", max_steps=3, progress=False)
    with_poses.run()
    no_poses = without_poses(kitti_copy, tmp_path / "no_poses")
    Trainer(config, no_poses, ["00"], tmp_path / "without", max_steps=3, progress=False).run()
    assert_same_curve(losses(tmp_path / "with"), losses(tmp_path / "without"))


def test_validation_without_ground_truth_scores_the_loss(kitti_copy, tmp_path):
    from selfvoxelo.losses import SelfSupervisedLoss
    from selfvoxelo.model import build_model
    from selfvoxelo.training.objective_module import SelfSupervisedModel
    from selfvoxelo.training.validation import Validator

    config = config_file(tmp_path)
    config = config.model_copy(
        update={
            "loss": config.loss.model_copy(update={"motion": "flow_fit"}),
            "train": config.train.model_copy(update={"validation_score": "loss"}),
        }
    )
    no_poses = without_poses(kitti_copy, tmp_path / "no_poses")
    torch.manual_seed(0)
    model = SelfSupervisedModel(build_model(config), SelfSupervisedLoss(config.loss)).eval()
    with torch.no_grad():
        score, summary = Validator(no_poses, "00", config, torch.device("cpu")).score(model)
        with_truth = Validator(kitti_copy, "00", config, torch.device("cpu"))
    assert math.isfinite(score) and summary.startswith("self-supervised loss") and "no ground truth" in summary
    assert with_truth.sequence.poses is None  # the loss reads none even where they are
    # the score does not follow the learnt uncertainty weights, which fall as training goes on
    with torch.no_grad():
        model.loss.u_alpha.s.fill_(-3.0)
        model.loss.u_beta.s.fill_(-5.0)
        moved_weights, _ = Validator(no_poses, "00", config, torch.device("cpu")).score(model)
    assert moved_weights == pytest.approx(score, rel=1e-6)


def erred(motion, yaw_deg: float = 0.0, forward_m: float = 0.0):
    """A pose-graph motion followed by an error: a further yaw and a step forward in the current sensor's frame."""
    from selfvoxelo.geometry import make_pose
    from selfvoxelo.geometry.rotations import so3_exp

    return motion @ make_pose(so3_exp(np.array([0.0, 0.0, math.radians(yaw_deg)])), np.array([forward_m, 0.0, 0.0]))


def test_icp_correction_is_the_estimates_error(sim_root):
    from selfvoxelo.datasets import open_dataset
    from selfvoxelo.evaluation.icp_agreement import icp_correction
    from selfvoxelo.preprocess import voxelize_sweeps

    # simulated: real KITTI sweeps are not deskewed, and there scan-to-scan ICP and the poses
    # disagree by ~0.1 deg a frame (KITTI 00, frames 4-5: -0.12 deg, 13 cm)
    sequence = open_dataset(sim_root, "00")
    grid = load_config("small").preprocess
    prev, curr = (voxelize_sweeps([sequence[t]], grid, "cpu") for t in (50, 51))
    truth = np.linalg.inv(sequence.poses[50]) @ sequence.poses[51]
    step = np.linalg.norm(truth[:3, 3])
    exact = icp_correction(prev.points, curr.points, curr.normals, truth)
    assert abs(exact.yaw_deg) < 0.05 and exact.displacement_m < 0.05 and np.linalg.norm(exact.translation) < 0.02
    for yaw, forward in ((-0.5, 0.0), (0.5, 0.0), (0.0, 0.3)):
        off = icp_correction(prev.points, curr.points, curr.normals, erred(truth, yaw, forward))
        assert off.yaw_deg == pytest.approx(yaw, abs=0.05)
        assert off.translation == pytest.approx((forward, 0.0, 0.0), abs=0.03)
        assert off.step_m == pytest.approx(step, abs=0.03)  # ICP's reading of the step is the truth's
        assert off.displacement_m > 5 * exact.displacement_m  # 0.5 deg moves a point 20 m out by 17 cm


def test_validation_by_icp_drift_reads_no_poses_and_sees_a_bias(kitti_copy, sim_root, tmp_path, monkeypatch):
    from selfvoxelo.datasets import open_dataset
    from selfvoxelo.evaluation.icp_agreement import SEGMENT_M
    from selfvoxelo.losses import SelfSupervisedLoss
    from selfvoxelo.model import build_model
    from selfvoxelo.odometry.network import NetworkOdometry
    from selfvoxelo.training.objective_module import SelfSupervisedModel
    from selfvoxelo.training.validation import Validator

    config = config_file(tmp_path)
    model = SelfSupervisedModel(build_model(config), SelfSupervisedLoss(config.loss)).eval()
    with_truth = Validator(kitti_copy, "00", config, torch.device("cpu"))  # auto with poses: the KITTI metric
    assert with_truth.kind == "t_rel"
    assert with_truth.score(model)[1].startswith("per-frame translation error")  # 5 frames: too short for 100 m
    # simulated (real sweeps are not deskewed: test_icp_correction_is_the_estimates_error), 4 pairs over 60 frames
    no_poses = linked_root(sim_root, tmp_path / "no_poses", poses=False)
    truth = open_dataset(sim_root, "00").poses
    config = config.model_copy(
        update={"train": config.train.model_copy(update={"validation_frames": 60, "validation_pairs": 4})}
    )
    validator = Validator(no_poses, "00", config, torch.device("cpu"))  # auto without: icp_drift
    assert validator.kind == "icp_drift" and validator.sequence.poses is None
    assert validator.pair_ends == [1, 20, 39, 59]
    motions = [np.linalg.inv(truth[t - 1]) @ truth[t] for t in validator.pair_ends]
    step = np.mean([np.linalg.norm(m[:3, 3]) for m in motions])

    def score_with(yaw_deg: float = 0.0, forward_m: float = 0.0) -> tuple[float, str]:
        # a net whose every motion is the truth followed by the same error
        estimates = iter([erred(m, yaw_deg, forward_m) for m in motions])
        monkeypatch.setattr(NetworkOdometry, "predict", lambda *args, **kwargs: next(estimates))
        return validator.score(model)

    exact, summary = score_with()
    assert "no ground truth" in summary and exact < 5.0  # ICP's own noise, against ~100 % for the biases below
    # |b| / d + h L / (2 d): a 0.3 deg heading bias makes ~40 m of lateral error over 450 m
    assert score_with(yaw_deg=-0.3)[0] == pytest.approx(100 * math.radians(0.3) * SEGMENT_M / (2 * step), rel=0.15)
    assert score_with(forward_m=-0.1)[0] == pytest.approx(100 * 0.1 / step, rel=0.15)
    strict = config.model_copy(update={"train": config.train.model_copy(update={"validation_score": "t_rel"})})
    with pytest.raises(ConfigError, match="t_rel needs the sequence's poses, and 00 has none"):
        Validator(no_poses, "00", strict, torch.device("cpu"))


def test_trained_net_runs_as_odometry_method(kitti_copy, tmp_path):
    config = config_file(tmp_path)
    run = tmp_path / "run"
    root = shutil.copytree(kitti_copy, tmp_path / "two", symlinks=True)  # 01: the same sweeps, held out
    shutil.copytree(root / "sequences" / "00", root / "sequences" / "01", symlinks=True)
    shutil.copy(root / "poses" / "00.txt", root / "poses" / "01.txt")
    with pytest.raises(ConfigError, match="--val-sequence 0: sequence 00 is also trained on"):
        Trainer(config, root, ["00"], run, max_steps=2, validation="0", progress=False)
    Trainer(config, root, ["00"], run, max_steps=2, validation="1", progress=False).run()
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "selfvoxelo",
            "odometry",
            "--data",
            str(kitti_copy),
            "--sequence",
            "00",
            "--method",
            "net",
            "--checkpoint",
            str(run / "checkpoints" / "best.pt"),
            "--out",
            str(tmp_path / "odo"),
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    import json

    timing = json.loads((tmp_path / "odo" / "timing.json").read_text())
    assert timing["frames"] == 11
    for stage in ("voxelize", "features", "regression"):
        assert timing["ms_per_frame"][stage] > 0
    assert (tmp_path / "odo" / "00.txt").is_file() and (tmp_path / "odo" / "metrics.json").is_file()
    # the checkpoint says what trained it, and a fine-tune adds its own run to the record
    runs = load_checkpoint(run / "checkpoints" / "last.pt")["runs"]
    assert [(r["data"], r["sequences"], r["steps"], r["config"]) for r in runs] == [
        (str(root), ["00"], 2, "test-small")
    ]
    tune = tmp_path / "tune"
    Trainer(config, root, ["01"], tune, max_steps=1, progress=False, init_from=run / "checkpoints" / "last.pt").run()
    runs = load_checkpoint(tune / "checkpoints" / "last.pt")["runs"]
    assert [(r["sequences"], r["steps"]) for r in runs] == [(["00"], 2), (["01"], 1)]
    assert runs[1]["init_from"] == str(run / "checkpoints" / "last.pt")


def test_bad_input(kitti_copy, tmp_path, monkeypatch):
    config = config_file(tmp_path)
    with pytest.raises(ConfigError, match="nope: not a config file, nor a built-in config"):
        load_config("nope")
    one = tmp_path / "one_sweep"
    (one / "sequences" / "00" / "velodyne").mkdir(parents=True)
    shutil.copy(kitti_copy / "sequences" / "00" / "calib.txt", one / "sequences" / "00")
    shutil.copy(kitti_copy / "sequences" / "00" / "velodyne" / "000000.bin", one / "sequences" / "00" / "velodyne")
    with pytest.raises(DataError, match="holds 1 sweep\\(s\\); training needs at least 2"):
        Trainer(config, one, ["00"], tmp_path / "r1", max_steps=1, progress=False)

    run = tmp_path / "r2"
    Trainer(config, kitti_copy, ["00"], run, max_steps=1, progress=False).run()
    with pytest.raises(ConfigError, match="already holds a training run; pass --resume"):
        Trainer(config, kitti_copy, ["00"], run, max_steps=2, progress=False)
    other = load_config("paper")
    with pytest.raises(ConfigError, match="trained with config 'test-small', which differs from config 'paper'"):
        Trainer(other, kitti_copy, ["00"], run, resume=True, progress=False).run()
    with pytest.raises(ConfigError, match="schedule spans 1 steps; resume with --max-steps 1"):
        Trainer(config, kitti_copy, ["00"], run, max_steps=2, resume=True, progress=False)

    # A full disk while saving: one clear line, and the previous checkpoint stays loadable.
    before = (run / "checkpoints" / "last.pt").read_bytes()

    def no_space(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", no_space)
    with pytest.raises(
        SelfVoxeLOError,
        match="last.pt: could not save the checkpoint \\(No space left on device\\); the previous one is intact",
    ):
        Trainer(config, kitti_copy, ["00"], run, resume=True, progress=False).run()
    assert (run / "checkpoints" / "last.pt").read_bytes() == before
    assert not [p for p in (run / "checkpoints").iterdir() if p.name.endswith(".tmp")]


@pytest.mark.filterwarnings("ignore:Detected call of `lr_scheduler.step\\(\\)` before `optimizer.step\\(\\)`")
def test_a_non_finite_gradient_skips_the_update_and_many_stop_the_run(kitti_copy, tmp_path, monkeypatch, caplog):
    from selfvoxelo.training.objective_module import SelfSupervisedModel

    forward = SelfSupervisedModel.forward

    def poisoned(self, prev, curr, teacher=None):  # the loss of the steps in poisoned.steps made NaN
        out = forward(self, prev, curr, teacher)
        poisoned.calls += 1
        return {**out, "total": out["total"] * float("nan")} if poisoned.calls in poisoned.steps else out

    monkeypatch.setattr(SelfSupervisedModel, "forward", poisoned)
    config = config_file(tmp_path)
    poisoned.calls, poisoned.steps = 0, {2}
    with caplog.at_level("WARNING", logger="selfvoxelo"):
        Trainer(config, kitti_copy, ["00"], tmp_path / "one", max_steps=3, progress=False).run()
    assert "step 2: the gradient is not finite (loss nan); the update is skipped" in caplog.text
    weights = torch.load(tmp_path / "one" / "checkpoints" / "last.pt", map_location="cpu", weights_only=False)["model"]
    assert all(torch.isfinite(w).all() for w in weights.values())

    monkeypatch.setattr(nonfinite_module, "NONFINITE_LIMIT", 2)
    poisoned.calls, poisoned.steps = 0, set(range(1, 100))
    with pytest.raises(SelfVoxeLOError, match="training diverged at step 2: 2 steps in a row had non-finite gradients"):
        Trainer(config, kitti_copy, ["00"], tmp_path / "all", max_steps=5, progress=False).run()


def test_a_bad_sweep_read_by_a_worker_is_one_line(kitti_copy, tmp_path):
    """A truncated .bin met in a DataLoader worker reaches the user as its own DataError, not as
    the loader's RuntimeError with the worker's traceback inside."""
    root = tmp_path / "truncated"
    velodyne = root / "sequences" / "00" / "velodyne"
    velodyne.mkdir(parents=True)
    shutil.copy(kitti_copy / "sequences" / "00" / "calib.txt", velodyne.parent)
    for name in ("000000.bin", "000001.bin"):
        shutil.copy(kitti_copy / "sequences" / "00" / "velodyne" / name, velodyne)
    bad = velodyne / "000001.bin"
    bad.write_bytes(bad.read_bytes()[: 1000 * 16 + 6])
    with pytest.raises(DataError, match="000001.bin: .*not a multiple of 16"):
        Trainer(config_file(tmp_path, workers=1), root, ["00"], tmp_path / "run", max_steps=2, progress=False).run()


def test_every_rank_gets_as_many_pairs():
    """Ranks that trained on different numbers of batches would wait on each other's collectives
    at an epoch's end for ever: the last size % world items are left out instead."""
    from selfvoxelo.training.sampler import ResumableSampler

    shares = [list(ResumableSampler(11, seed=3, rank=r, world_size=3)) for r in range(3)]
    assert [len(s) for s in shares] == [3, 3, 3]
    items = [k for share in shares for _, k in share]
    assert len(set(items)) == 9 and set(items) <= set(range(11))
    assert sorted(k for _, k in ResumableSampler(11, seed=3)) == list(range(11))  # one rank: all of them


def test_cli_unknown_config_is_one_line(kitti_copy, tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "selfvoxelo",
            "train",
            "--config",
            "huge",
            "--data",
            str(kitti_copy),
            "--sequences",
            "00",
            "--out",
            str(tmp_path / "r"),
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == (
        "error: huge: not a config file, nor a built-in config (paper, small, small_sim_highways)"
    )


def test_two_gloo_ranks_hold_identical_weights(kitti_copy, tmp_path):
    config = tmp_path / "test-small.yaml"
    config.write_text(TEST_CONFIG.format(workers=0, ema_decay=0.9))
    worker = Path(__file__).with_name("ddp_worker.py")
    env = {**os.environ, "PYTHONPATH": str(REPO / "src"), "OMP_NUM_THREADS": "1"}
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--nproc_per_node",
            "2",
            "--master_port",
            "29533",
            str(worker),
            str(config),
            str(kitti_copy),
            str(tmp_path / "ddp"),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    rank0 = torch.load(tmp_path / "ddp" / "rank0.pt")
    rank1 = torch.load(tmp_path / "ddp" / "rank1.pt")
    assert rank0.keys() == rank1.keys()
    for key in rank0:
        assert torch.equal(rank0[key], rank1[key]), key
    initial = torch.load(tmp_path / "ddp" / "initial.pt")
    assert any(not torch.equal(initial[k], rank0[k]) for k in rank0)  # they trained, identically
    assert (tmp_path / "ddp" / "run" / "checkpoints" / "last.pt").is_file()


def test_ablation_trains_each_variant_and_writes_the_table(kitti_copy, tmp_path):
    import json

    import yaml

    from selfvoxelo.training.ablation import run_ablation

    full = "L_sr, L_ra, L_tr, L_fs"
    results = run_ablation(
        config_file(tmp_path),
        kitti_copy,
        ["00"],
        ["00"],
        tmp_path / "abl",
        minutes=None,
        epsilons=(0.1, 1.0),
        eval_frames="0:4",
        progress=False,
        max_steps=1,
        variants=("L_sr", full),
    )
    assert list(results) == ["L_sr", full, "epsilon=0.1", "epsilon=1"]
    assert all(r["steps"] == 1 for r in results.values())
    assert results["epsilon=0.1"] is results[full]  # the config's own epsilon is not trained twice
    runs = tmp_path / "abl" / "runs"
    lone = yaml.safe_load((runs / "variants" / "sr" / "config.yaml").read_text())["loss"]
    assert (
        lone["spherical"],
        lone["range_alignment"],
        lone["transformation_residual"],
        lone["flow_supervision"],
        lone["confidence"],
    ) == (True, False, False, False, False)
    assert yaml.safe_load((runs / "epsilon" / "1" / "config.yaml").read_text())["loss"]["epsilon"] == 1.0
    assert not (runs / "epsilon" / "0.1").exists()
    scored = json.loads((tmp_path / "abl" / "results.json").read_text())["L_sr"]["test"]["sequences"]["00"]
    assert scored["segments"] == 0 and scored["rpe_m"] > 0  # 4 frames: no 100 m segment, a finite RPE
    table = (tmp_path / "abl" / "table.md").read_text()
    assert "| Avg. t_rel (%) |" in table and "1 steps" in table and "| 1 |" in table
    assert (tmp_path / "abl" / "epsilon.png").read_bytes()[:4] == b"\x89PNG"


def test_augmentation_keeps_the_pair_rigid_and_reverses_about_half():
    import numpy as np

    from selfvoxelo import geometry as g
    from selfvoxelo.config import TrainConfig
    from selfvoxelo.training.augment import augment_pair

    def augmentation(**on):  # every augmentation off but those named
        return TrainConfig(**{"max_yaw_deg": 0.0, "point_dropout": 0.0, "reverse_pairs": 0.0, **on})

    rng = np.random.default_rng(3)
    prev = np.hstack([rng.uniform(-30, 30, (500, 3)), rng.uniform(0, 1, (500, 1))]).astype(np.float32)
    motion = g.make_pose(g.so3_exp(np.radians([0.0, 0.0, 2.0])), np.array([0.8, 0.1, 0.0]))
    curr = prev.copy()
    curr[:, :3] = prev[:, :3] @ motion[:3, :3].T + motion[:3, 3]

    def fitted(a, b):  # the rigid motion taking a's points onto b's (Kabsch)
        ca, cb = a.mean(0), b.mean(0)
        u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
        r = (u @ np.diag([1, 1, np.linalg.det(u @ vt)]) @ vt).T
        return g.make_pose(r, cb - r @ ca)

    reversed_ = 0
    for seed in range(200):
        a, b, _ = augment_pair(
            prev, curr, np.random.default_rng(seed), augmentation(max_yaw_deg=5.0, reverse_pairs=0.5)
        )
        found = fitted(a[:, :3].astype(np.float64), b[:, :3].astype(np.float64))
        # A rotation about z conjugates the motion: same angle and translation length, or their inverse.
        assert np.degrees(g.rotation_angle(found[:3, :3])) == pytest.approx(2.0, abs=1e-3)
        assert np.linalg.norm(found[:3, 3]) == pytest.approx(np.linalg.norm(motion[:3, 3]), abs=1e-4)
        reversed_ += bool(found[0, 3] < 0)
    assert 70 < reversed_ < 130
    a, b, _ = augment_pair(prev, curr, np.random.default_rng(0), augmentation())
    assert a is prev and b is curr

    # The shift of the current sweep adds to the translation alone, uniformly within +-1 m in x and
    # in y; the mirror turns the pair's 2 degree left turn into a right one and flips its y.
    shifts = []
    for seed in range(200):
        a, b, _ = augment_pair(prev, curr, np.random.default_rng(seed), augmentation(relative_shift_m=(1.0, 1.0)))
        found = fitted(a[:, :3].astype(np.float64), b[:, :3].astype(np.float64))
        np.testing.assert_allclose(found[:3, :3], motion[:3, :3], atol=1e-5)
        shifts.append(found[:3, 3] - motion[:3, 3])
    shifts = np.array(shifts)
    assert np.abs(shifts[:, :2]).max() <= 1.0 + 1e-4 and np.abs(shifts[:, :2]).max(0).min() > 0.9
    assert np.abs(shifts[:, 2]).max() < 1e-4
    mirrored = 0
    for seed in range(200):
        a, b, _ = augment_pair(prev, curr, np.random.default_rng(seed), augmentation(mirror_pairs=0.5))
        found = fitted(a[:, :3].astype(np.float64), b[:, :3].astype(np.float64))
        yaw = np.degrees(np.arctan2(found[1, 0], found[0, 0]))
        assert yaw == pytest.approx(2.0, abs=1e-3) or yaw == pytest.approx(-2.0, abs=1e-3)
        assert found[1, 3] == pytest.approx(0.1 if yaw > 0 else -0.1, abs=1e-4)
        mirrored += bool(yaw < 0)
    assert 70 < mirrored < 130


def test_augmentation_carries_a_teacher_motion_to_the_augmented_pair():
    """Whatever the draw (yaw, shift, mirror, reverse), the motion returned is the rigid motion
    that takes the augmented previous sweep onto the augmented current one."""
    import numpy as np

    from selfvoxelo import geometry as g
    from selfvoxelo.config import TrainConfig
    from selfvoxelo.training.augment import augment_pair

    cfg = TrainConfig(
        max_yaw_deg=30.0, relative_shift_m=(0.5, 1.0), mirror_pairs=0.5, point_dropout=0.0, reverse_pairs=0.5
    )
    rng = np.random.default_rng(4)
    prev = np.hstack([rng.uniform(-30, 30, (300, 3)), rng.uniform(0, 1, (300, 1))]).astype(np.float32)
    motion = g.make_pose(g.so3_exp(np.radians([1.0, -0.5, 7.0])), np.array([2.5, 0.3, 0.1]))
    curr = prev.copy()
    curr[:, :3] = prev[:, :3] @ motion[:3, :3].T + motion[:3, 3]
    for seed in range(50):
        a, b, m = augment_pair(prev, curr, np.random.default_rng(seed), cfg, motion)
        moved = a[:, :3].astype(np.float64) @ m[:3, :3].T + m[:3, 3]
        np.testing.assert_allclose(moved, b[:, :3], atol=2e-4)
    assert augment_pair(prev, curr, np.random.default_rng(0), cfg)[2] is None


def test_the_weight_average_follows_a_step_change_geometrically():
    """After a weight jumps from 1 to 0, an average with decay d holds d^k after k updates (once past
    its warm-up, whose decay (1 + n) / (10 + n) after n updates is below 0.5 until n = 8)."""
    net = torch.nn.BatchNorm1d(1)
    average = WeightAverage(net, decay=0.5)
    for _ in range(20):  # past the warm-up; the weight is still its initial 1
        average.update(net)
    with torch.no_grad():
        net.weight.fill_(0.0)
        net.num_batches_tracked.fill_(7)
    for k in range(1, 4):
        average.update(net)
        assert float(average.average["weight"]) == pytest.approx(0.5**k)
    assert int(average.average["num_batches_tracked"]) == 7  # integer buffers are copied
    with average.swapped_into(net):
        assert float(net.weight.detach()) == pytest.approx(0.125)
    assert float(net.weight.detach()) == 0.0


def test_a_fine_tune_starts_from_another_runs_weights(kitti_copy, tmp_path):
    config = config_file(tmp_path)
    Trainer(config, kitti_copy, ["00"], tmp_path / "first", max_steps=2, progress=False).run()
    start = tmp_path / "first" / "checkpoints" / "last.pt"
    stored = load_checkpoint(start)

    # more voxels kept is allowed: the cap is not part of what a voxel means
    wider = config.model_copy(update={"preprocess": config.preprocess.model_copy(update={"max_voxels": 24000})})
    tune = Trainer(wider, kitti_copy, ["00"], tmp_path / "tune", max_steps=1, progress=False, init_from=start)
    model, _, _, _ = tune._build()
    tune.checkpoints.start_from(model, wider)
    for name, value in model.net.state_dict().items():
        assert torch.equal(value, stored["model"][name]), name
    for name, value in model.loss.state_dict().items():
        assert torch.equal(value, stored["loss"][name]), name
    tune.run()
    tuned = load_checkpoint(tmp_path / "tune" / "checkpoints" / "last.pt")
    assert tuned["training"]["step"] == 1 and tuned["training"]["total_steps"] == 1  # its own schedule
    assert tuned["config"]["preprocess"]["max_voxels"] == 24000

    with pytest.raises(ConfigError, match="a resumed run already has its weights"):
        Trainer(config, kitti_copy, ["00"], tmp_path / "first", resume=True, init_from=start, progress=False)
    other = tmp_path / "paper.pt"
    torch.save({"config": load_config("paper").to_dict(), "model": {}}, other)
    with pytest.raises(
        ConfigError,
        match="--init-from .*paper.pt: trained with config 'paper', which differs from "
        "config 'test-small' in preprocess.voxel_size",
    ):
        Trainer(config, kitti_copy, ["00"], tmp_path / "r3", max_steps=1, init_from=other, progress=False).run()


def test_checkpoints_by_wall_time_as_well_as_by_steps(kitti_copy, tmp_path, monkeypatch):
    """With checkpoint_every far off, last.pt is still written once `checkpoint_minutes` have gone."""
    saved = []
    original = trainer_module.RunCheckpoints.save
    monkeypatch.setattr(
        trainer_module.RunCheckpoints,
        "save",
        lambda self, path, *a, **k: (saved.append((path.name, a[3]["step"])), original(self, path, *a, **k)),
    )
    base = config_file(tmp_path)
    train = base.train.model_copy(update={"checkpoint_every": 1000, "checkpoint_minutes": 1e-9})
    config = base.model_copy(update={"train": train})
    Trainer(config, kitti_copy, ["00"], tmp_path / "timed", max_steps=3, progress=False).run()
    assert [step for name, step in saved if name == "last.pt"] == [1, 2, 3, 3]
    saved.clear()
    train = train.model_copy(update={"checkpoint_minutes": 0.0})
    Trainer(
        base.model_copy(update={"train": train}), kitti_copy, ["00"], tmp_path / "steps", max_steps=3, progress=False
    ).run()
    assert [step for name, step in saved if name == "last.pt"] == [3]  # by steps only: the end


def test_a_corrupt_last_checkpoint_falls_back_on_the_one_before(kitti_copy, tmp_path, caplog):
    config = config_file(tmp_path)
    run = tmp_path / "run"
    Trainer(config, kitti_copy, ["00"], run, max_steps=3, progress=False).run()
    last, previous = run / "checkpoints" / "last.pt", run / "checkpoints" / "previous.pt"
    assert load_checkpoint(previous)["training"]["step"] == 3  # the end writes step 3 again
    (run / "checkpoints" / "last.pt").write_bytes(last.read_bytes()[:1000])  # a write cut short
    with caplog.at_level("WARNING", logger="selfvoxelo"):
        summary = Trainer(config, kitti_copy, ["00"], run, max_steps=3, resume=True, progress=False).run()
    assert "last.pt: not a readable checkpoint" in caplog.text and "resuming from previous.pt (step 3)" in caplog.text
    assert summary.steps == 3 and load_checkpoint(last)["training"]["step"] == 3
    last.write_bytes(b"garbage")
    previous.write_bytes(b"garbage")
    with pytest.raises(
        DataError, match="neither last.pt .* nor previous.pt .* is readable: start afresh with --overwrite"
    ):
        Trainer(config, kitti_copy, ["00"], run, max_steps=3, resume=True, progress=False)
    previous.unlink()
    with pytest.raises(DataError, match="no previous.pt to fall back on: start afresh with --overwrite"):
        Trainer(config, kitti_copy, ["00"], run, max_steps=3, resume=True, progress=False)


def test_weights_that_do_not_fit_their_config_are_one_line(tmp_path):
    from selfvoxelo.zoo import shipped_model

    state = torch.load(shipped_model(), weights_only=True)
    first = next(iter(state["model"]))
    state["model"][first] = torch.zeros(3)
    bad = tmp_path / "bad.pt"
    torch.save(state, bad)
    with pytest.raises(DataError, match="bad.pt: its weights do not fit its stored config \\(size mismatch for "):
        load_model(bad)
    out = subprocess.run(
        [sys.executable, "-m", "selfvoxelo", "odometry", "--data", str(tmp_path), "--method", "net"]
        + ["--checkpoint", str(bad), "--out", str(tmp_path / "run")],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "do not fit its stored config" in out.stderr


def test_a_teacher_trajectory_gives_each_pair_its_motion(kitti_copy, tmp_path):
    """With a teacher (here one that happens to be exact: the poses file), a pair of any gap comes
    with the motion that lays its previous sweep onto its current one, and training scores L_tr
    against it; a training sequence without a teacher file is one line naming the file."""
    from scipy.spatial import cKDTree

    from selfvoxelo.training.pairs import SweepPairs, open_training_sequences
    from selfvoxelo.training.teacher import TeacherTrajectories

    teacher = tmp_path / "teacher"
    teacher.mkdir()
    shutil.copy(kitti_copy / "poses" / "00.txt", teacher / "00.txt")
    sequences = open_training_sequences(kitti_copy, ["00"])
    pairs = SweepPairs(sequences, (1, 3), TeacherTrajectories(teacher, sequences))
    for k in (0, len(pairs) - 1):  # gaps of 1 and 3 sweeps (0.6 and 2.1 m)
        prev, curr, motion = pairs[k]
        above = prev[:, 2] > -1.0  # the structure: the ground's rings move with the sensor
        tree = cKDTree(curr[curr[:, 2] > -1.0, :3])
        moved = prev[:, :3] @ motion[:3, :3].T + motion[:3, 3]
        still, fitted = (float(np.median(tree.query(p[above])[0])) for p in (prev[:, :3], moved))
        assert fitted < 0.05 and still > 1.5 * fitted, (k, still, fitted)
    assert SweepPairs(sequences, (1,))[0][2] is None

    config = config_file(tmp_path)
    run = tmp_path / "taught"
    Trainer(config, kitti_copy, ["00"], run, max_steps=2, progress=False, teacher=teacher).run()
    Trainer(config, kitti_copy, ["00"], tmp_path / "plain", max_steps=2, progress=False).run()
    taught, plain = losses(run), losses(tmp_path / "plain")
    assert taught[0]["sr"] == pytest.approx(plain[0]["sr"], rel=1e-4)  # the same first prediction
    assert taught[0]["tr"] != pytest.approx(plain[0]["tr"], rel=1e-3)  # scored against another target

    (teacher / "00.txt").unlink()
    with pytest.raises(DataError, match="00.txt"):
        TeacherTrajectories(teacher, sequences)
