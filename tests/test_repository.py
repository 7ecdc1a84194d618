"""The repository as a product: no machine's paths in it, generated docs up to date, a wheel that
carries the shipped model and configs, and a smoke test of every script and research probe."""

import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

# Absolute paths of a home or work folder: what a user's machine does not have.
MACHINE_PATH = re.compile(r"(?<![\w.])/(?:work|root|home|Users|tmp)/[\w.-]+")
TEXT_SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".txt", ".sh", ".cfg", ""}


def tracked_text_files() -> list:
    names = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    return [REPO / name for name in names if (REPO / name).suffix in TEXT_SUFFIXES and (REPO / name).is_file()]


def test_no_tracked_file_names_a_path_of_this_machine():
    found = []
    for path in tracked_text_files():
        if path.name == "test_repository.py":
            continue
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            found += [f"{path.relative_to(REPO)}:{number}: {m}" for m in MACHINE_PATH.findall(line)]
    assert not found, "\n".join(found)


def test_the_pattern_finds_machine_paths():
    assert MACHINE_PATH.findall("see /work/data/bench and /root/x, not ../shared/data or results/demo")
    assert not MACHINE_PATH.findall("results/tmp/x, src/selfvoxelo/home.py, https://example.org/home/page")


def test_the_configuration_page_is_generated_from_the_config_models():
    from selfvoxelo.config_docs import configuration_markdown

    page = (REPO / "docs" / "configuration.md").read_text()
    assert page == configuration_markdown(), "docs/configuration.md is stale: run `make docs`"
    for key in ("refine_passes", "max_voxels", "downsampling_m", "max_range_m", "own_yaw_bias_deg"):
        assert f"`{key}`" in page or f".{key}`" in page


def test_the_readme_is_a_newcomers_page():
    readme = (REPO / "README.md").read_text()
    assert len(readme.splitlines()) <= 200
    for link in re.findall(r"\]\(((?:docs|research)/[^)#]+)", readme):
        assert (REPO / link).exists(), link


@pytest.mark.slow
def test_the_wheel_carries_the_shipped_model_and_the_configs(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(REPO),
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    (wheel,) = tmp_path.glob("selfvoxelo-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "selfvoxelo/zoo/selfvoxelo-small-sim.pt" in names
    assert {f"selfvoxelo/configs/{n}.yaml" for n in ("paper", "small", "small_sim_highways")} <= names


def run(*args, **kwargs):
    return subprocess.run([*map(str, args)], capture_output=True, text=True, cwd=REPO, **kwargs)


def test_device_check_runs_its_steps_and_keeps_their_logs(tmp_path):
    """scripts/device_check.sh on the CPU, its device tests alone (they skip without a GPU)."""
    env = {**os.environ, "OUT": str(tmp_path), "DEVICE": "cpu", "ONLY": "tests", "PYTHON": sys.executable}
    out = run("bash", REPO / "scripts" / "device_check.sh", env=env)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "=== tests:" in out.stdout and (tmp_path / "tests.txt").is_file()


def test_error_decomposition_probe(sim_kitti, tmp_path):
    est = subprocess.run(
        [
            sys.executable,
            "-m",
            "selfvoxelo",
            "odometry",
            "--data",
            sim_kitti,
            "--sequence",
            "00",
            "--method",
            "gicp",
            "--out",
            tmp_path,
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    assert est.returncode == 0, est.stderr
    out = run(
        sys.executable,
        "research/error_decomposition.py",
        "--data",
        sim_kitti,
        "--sequence",
        "00",
        "--estimate",
        tmp_path / "00.txt",
    )
    assert out.returncode == 0, out.stderr
    assert "true rotation" in out.stdout


def test_error_decomposition_takes_a_scale_error_apart(tmp_path):
    """Pose files alone: a 1 % scale error on a curving 300 m drive reads 1 % t_rel, and the true step
    lengths remove it; the first 150 frames read the same."""
    from selfvoxelo.geometry.pose_files import write_kitti_poses

    n = 301
    yaw = np.radians(0.2) * np.arange(n)  # about the camera's y axis, 0.2 deg a frame
    c, s = np.cos(yaw), np.sin(yaw)
    truth = np.tile(np.eye(4), (n, 1, 1))
    truth[:, 0, 0], truth[:, 0, 2], truth[:, 2, 0], truth[:, 2, 2] = c, s, -s, c
    steps = np.stack([s, np.zeros(n), c], axis=1)  # 1 m a frame along the camera's z, its forward
    truth[:, :3, 3] = np.cumsum(steps, axis=0) - steps[0]
    estimate = truth.copy()
    estimate[:, :3, 3] *= 1.01
    write_kitti_poses(tmp_path / "truth.txt", truth)
    write_kitti_poses(tmp_path / "estimate.txt", estimate)
    for frames in ([], ["--frames", "150"]):
        args = ["--ground-truth", tmp_path / "truth.txt", "--estimate", tmp_path / "estimate.txt", *frames]
        out = run(sys.executable, "research/error_decomposition.py", *args)
        assert out.returncode == 0, out.stderr
        rows = dict(re.findall(r"\| ([a-z ]+) \| ([0-9.]+) \|", out.stdout))
        assert rows["as estimated"] == "1.00" and rows["true rotation"] == "1.00"
        assert rows["true step lengths"] == "0.00"
    out = run(sys.executable, "research/error_decomposition.py", *args[:4], "--frames", "400")
    assert out.returncode != 0 and "--frames 400" in out.stderr and "Traceback" not in out.stderr


def test_ground_truth_revisits_reads_a_height_drift(tmp_path):
    """Two laps of a 50 m circle, 1 m a frame: a height that climbs 0.8 m a lap reads 0.80 m at every
    revisit, a level one 0.00; a drive that never comes back has no revisit."""
    from selfvoxelo.geometry.pose_files import write_kitti_poses

    n = 629  # two laps of 314 frames and the first frame again
    angle = np.arange(n) / 50.0
    for name, climb in (("level", 0.0), ("climbing", 0.8)):
        poses = np.tile(np.eye(4), (n, 1, 1))
        poses[:, 0, 3], poses[:, 2, 3] = 50 * np.sin(angle), 50 * (1 - np.cos(angle))
        poses[:, 1, 3] = -climb * angle / (2 * np.pi)  # camera y points down
        write_kitti_poses(tmp_path / f"{name}.txt", poses)
    straight = np.tile(np.eye(4), (n, 1, 1))
    straight[:, 2, 3] = np.arange(n)
    write_kitti_poses(tmp_path / "straight.txt", straight)
    paths = [tmp_path / f"{name}.txt" for name in ("level", "climbing", "straight")]
    out = run(sys.executable, "research/ground_truth_revisits.py", *paths)
    assert out.returncode == 0, out.stderr
    rows = {line.split("|")[1].strip(): line.split("|")[3:5] for line in out.stdout.splitlines()[2:]}
    assert int(rows["level.txt"][0]) > 0 and float(rows["level.txt"][1]) == 0.0
    assert float(rows["climbing.txt"][1]) == 0.80
    assert rows["straight.txt"][0].strip() == "0"


def test_displacement_probe(sim_kitti):
    out = run(
        sys.executable,
        "research/displacement_probe.py",
        "--data",
        sim_kitti,
        "--sequence",
        "00",
        "--frames",
        "3",
        "--x-shifts",
        "1",
        "--one-pass",
    )
    assert out.returncode == 0, out.stderr
    assert "| +1.00 |" in out.stdout


def test_step_error_probe(sim_kitti):
    out = run(
        sys.executable, "research/step_error.py", "--data", sim_kitti, "--sequence", "00", "--gaps", "1", "3",
        "--frames", "2", "5",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    rows = [line for line in out.stdout.splitlines() if "selfvoxelo-small-sim.pt" in line]
    assert [row.split("|")[2].strip() for row in rows] == ["1", "3"]
    assert all(float(row.split("|")[3]) < 5.0 for row in rows)  # metres: a reading, not garbage


def test_warped_refinement_probe(sim_kitti, tmp_path):
    """The warp moves a BEV map by whole cells exactly; the probe runs `net` with warped passes."""
    import importlib.util

    import torch

    spec = importlib.util.spec_from_file_location("warped_refinement", REPO / "research" / "warped_refinement.py")
    probe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(probe)
    grid = probe.VoxelGrid((0.1, 0.1, 0.2), (-70.4, -38.4, -3.0), (40, 768, 1408))
    bev = torch.rand(1, 4, 96, 176)
    still = probe.warp_bev(bev, grid, [(np.eye(3), np.zeros(3))])
    assert torch.allclose(still, bev, atol=1e-4)  # float32 cell arithmetic
    ahead = probe.warp_bev(bev, grid, [(np.eye(3), np.array([0.8, 0.0, 0.0]))])  # one cell forward
    assert torch.allclose(ahead[..., 1:], bev[..., :-1], atol=1e-4) and ahead[..., 0].abs().max() == 0
    out = run(
        sys.executable, "research/warped_refinement.py", "odometry", "--data", sim_kitti, "--sequence", "00",
        "--method", "net", "--option", "refine_passes=2", "--frames", "0:4", "--out", tmp_path / "warped", "--quiet",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert len((tmp_path / "warped" / "00.txt").read_text().splitlines()) == 4


def test_weak_directions_probe(sim_kitti):
    out = run(sys.executable, "research/weak_directions.py", "--data", sim_kitti, "--sequence", "00", "--frames", "0:6")
    assert out.returncode == 0, out.stderr
    bands = [line.split() for line in out.stdout.splitlines()[2:]]
    assert sum(int(band[1]) for band in bands) == 5  # every fit falls in one band of shares
    assert "5 fits" in out.stdout


def test_step_lengths_probe(sim_kitti):
    truth = Path(sim_kitti) / "poses" / "00.txt"  # the truth read as an estimate: no shortfall
    out = run(sys.executable, "research/step_lengths.py", "--data", sim_kitti, "--sequence", "00", "--estimate", truth)
    assert out.returncode == 0, out.stderr
    rows = [line.split() for line in out.stdout.splitlines()[1:]]
    assert rows and all(float(row[1]) > 0.1 and abs(float(row[2])) < 1e-3 for row in rows)


def test_first_fit_probe(kitti_sweeps):
    """On a town at speed every point reads the steps once the fit has its last motion; the ground
    within 20 m alone, a sensor-fixed ring pattern, holds the fit near the identity."""
    out = run(sys.executable, "research/first_fit.py", "--data", kitti_sweeps, "--sequence", "00")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    true = [float(s) for s in lines[0].split("true: ")[1].split(" m)")[0].split()]
    rows = {line[:28].strip(): [float(s) for s in line[28:].split()] for line in lines[1:]}
    assert len(rows) == 5 and all(len(row) == 1 + len(true) for row in rows.values())  # the share, then the steps
    every, near = (np.array(rows[name][1:]) for name in ("every point", "ground within 20 m only"))
    assert rows["every point"][0] == 1.0
    assert abs(every[-1] - true[-1]) < 0.25 and near.mean() < 0.3 * every.mean()


def laser_offsets_found(root: Path) -> list[float]:
    """The probe's line over each block on sequence 07: h of the top and bottom laser, metres."""
    out = run(sys.executable, "research/laser_offsets.py", "--data", root, "--sequence", "07", "--frames", "0", "2")
    assert out.returncode == 0, out.stderr
    blocks = re.findall(r"h from (-?[0-9.]+) m \(top laser\) to (-?[0-9.]+) m", out.stdout)
    return [float(h) for block in blocks for h in block]


def test_laser_offsets_probe_reads_the_offsets_the_simulator_was_given(tmp_path):
    """Sweeps cast from the offsets alone (no other effect, no motion within a sweep) give them back."""
    from selfvoxelo.hdl64 import LASER_OFFSETS_M
    from selfvoxelo.simulation import SensorConfig, SimulationConfig, write_sequence

    sensor = SensorConfig.ideal(laser_offsets=True, azimuth_step_deg=0.5)
    write_sequence(tmp_path, "07", 3, 5, SimulationConfig(profile="urban", sensor=sensor))
    np.testing.assert_allclose(laser_offsets_found(tmp_path), LASER_OFFSETS_M[[0, 31, 32, 63]], atol=0.001)


def test_laser_offsets_probe_reads_the_offsets_of_real_sweeps(real_kitti):
    """Real KITTI 07 (0.1 m a frame) gives the line the simulator took from it."""
    from selfvoxelo.hdl64 import LASER_OFFSETS_M

    np.testing.assert_allclose(laser_offsets_found(real_kitti), LASER_OFFSETS_M[[0, 31, 32, 63]], atol=0.002)


def verdicts(root: Path, sequence: str, *frames: int) -> list[str]:
    """The raw-or-compensated probe's verdict on each frame."""
    out = run(
        sys.executable, "research/raw_or_compensated.py", "--data", root, "--sequence", sequence, "--frames", *frames
    )
    assert out.returncode == 0, out.stderr
    return [line.split("deg")[-1].strip() for line in out.stdout.splitlines()[1:]]


def test_raw_or_compensated_probe_tells_the_simulators_two_kinds_of_sweep(tmp_path):
    """Sweeps recorded on the move, written raw and compensated by the true motion: the probe
    names each. No suspension: the probe assumes a smooth motion within a sweep, and the
    suspension's answer to the drive's speed steps kicks the pitch."""
    from selfvoxelo.simulation import SensorConfig, SimulationConfig, write_sequence

    for compensated in (False, True):
        sensor = SensorConfig.ideal(laser_offsets=True, distortion=True, compensated=compensated, azimuth_step_deg=0.5)
        config = SimulationConfig(profile="urban", sensor=sensor, suspension=False)
        write_sequence(tmp_path / str(compensated), "00", 24, 5, config)
        assert verdicts(tmp_path / str(compensated), "00", 20, 22) == ["compensated" if compensated else "raw"] * 2


def test_raw_or_compensated_probe_on_real_sweeps(real_kitti):
    """KITTI compensated 00's sweeps for the motion, not 07's."""
    assert verdicts(real_kitti, "00", 1, 5) == ["compensated"] * 2
    assert verdicts(real_kitti, "07", 1, 3) == ["raw"] * 2


def test_sim_vs_kitti_probe(sim_kitti, tmp_path):
    png = tmp_path / "panels.png"
    out = run(sys.executable, "research/sim_vs_kitti.py", "--out", png, "--kitti", sim_kitti, "--frame", "5")
    assert out.returncode == 0, out.stderr
    assert png.read_bytes()[:4] == b"\x89PNG"
