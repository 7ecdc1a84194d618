"""Output folders are checked before any work: a file, an unwritable folder or earlier results are
one line at the start, and `--overwrite` removes exactly what the command writes."""

import json
import os

import pytest
import yaml
from conftest import one_line_error, run_cli

from selfvoxelo.errors import DataError
from selfvoxelo.output_folder import BENCHMARK, ODOMETRY, TRAINING, prepare_output, writable_file, writable_folder


def test_a_file_or_an_unwritable_place_is_refused(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    with pytest.raises(DataError, match="is a file; --out needs a folder"):
        writable_folder(a_file)
    with pytest.raises(DataError, match="cannot create the --out folder"):
        writable_folder(a_file / "below")
    with pytest.raises(DataError, match="is a folder; --out names the file to write"):
        writable_file(tmp_path)
    if os.geteuid() != 0:  # root writes through permission bits
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        with pytest.raises(DataError, match="is not writable"):
            writable_folder(locked)
    if os.path.isdir("/sys/kernel"):  # sysfs takes no new file, not even from root
        with pytest.raises(DataError, match="is not writable"):
            writable_folder("/sys/kernel")


def test_earlier_results_are_refused_and_overwrite_clears_only_the_commands_own(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    for name in ("07.txt", "07_tum.txt", "metrics.json", "timing.json", "config.yaml", "07_trajectory.png"):
        (run / name).write_text("old")
    (run / "calib.txt").write_text("a user's file: no 07_tum.txt partner")
    (run / "notes.md").write_text("kept")
    with pytest.raises(DataError, match=r"already holds results of `odometry` .*pass --overwrite"):
        prepare_output(run, ODOMETRY, overwrite=False)
    prepare_output(run, ODOMETRY, overwrite=True)
    assert sorted(p.name for p in run.iterdir()) == ["calib.txt", "notes.md"]
    bench = tmp_path / "bench"
    (bench / "runs" / "gicp" / "07").mkdir(parents=True)
    (bench / "plots").mkdir()
    (bench / "table.md").write_text("old")
    with pytest.raises(DataError, match="`benchmark`"):
        prepare_output(bench, BENCHMARK, overwrite=False)
    prepare_output(bench, BENCHMARK, overwrite=True)
    assert list(bench.iterdir()) == []
    train = tmp_path / "train"
    (train / "tb").mkdir(parents=True)
    with pytest.raises(DataError, match="pass --resume to continue it, or --overwrite"):
        prepare_output(train, TRAINING, overwrite=False)


def test_odometry_refuses_a_bad_out_before_any_frame(sim_kitti, tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    args = ["odometry", "--data", sim_kitti, "--sequence", "07", "--method", "gicp", "--quiet"]
    one_line_error(run_cli(*args, "--out", a_file), "a_file: is a file")
    one_line_error(run_cli(*args, "--out", a_file / "run"), "cannot create the --out folder")
    run = tmp_path / "run"
    assert run_cli(*args, "--out", run).returncode == 0
    (run / "00.txt").write_text("another sequence's stale run")
    (run / "00_tum.txt").write_text("")
    one_line_error(run_cli(*args, "--out", run), "already holds results of `odometry`", "--overwrite")
    out = run_cli(*args, "--out", run, "--overwrite")
    assert out.returncode == 0, out.stderr
    assert not (run / "00.txt").exists() and (run / "07.txt").is_file()
    one_line_error(run_cli(*args, "--out", tmp_path / "other", "--frames", "0:99999"), "sequence 07 has 5 sweeps")
    assert not (tmp_path / "other").exists()  # refused before the folder was made


def test_benchmark_refuses_earlier_results_and_overwrite_removes_stale_runs(sim_kitti, tmp_path):
    args = ["benchmark", "--data", sim_kitti, "--sequences", "07", "--methods", "zero-motion", "--quiet"]
    assert run_cli(*args, "--out", tmp_path).returncode == 0
    stale = tmp_path / "runs" / "gicp" / "00"
    stale.mkdir(parents=True)
    one_line_error(run_cli(*args, "--out", tmp_path), "already holds results of `benchmark`")
    out = run_cli(*args, "--out", tmp_path, "--overwrite")
    assert out.returncode == 0, out.stderr
    assert not stale.parent.exists() and set(json.loads((tmp_path / "results.json").read_text())) == {"zero-motion"}
    table = (tmp_path / "table.md").read_text()  # 07 is 5 sweeps: no 100 m segment, but ATE and RPE
    assert "| zero-motion | - | - |" in table and "## Trajectory errors" in table
    assert "t_rel and r_rel need a path of at least 100 m, which 07" in table
    one_line_error(
        run_cli(*args[:-2], "zero-motion", "zero-motion", "--out", tmp_path / "b"), "zero-motion named twice"
    )


def test_train_checks_its_folder_and_takes_a_seed(sim_kitti, tmp_path):
    run = tmp_path / "run"
    (run / "tb").mkdir(parents=True)  # the events of a run that never reached a checkpoint
    args = ["train", "--config", "small", "--data", sim_kitti, "--sequences", "00", "--quiet"]
    one_line_error(run_cli(*args, "--out", run, "--max-steps", "1"), "pass --resume to continue it, or --overwrite")
    one_line_error(run_cli(*args, "--out", run, "--resume", "--overwrite"), "choose one")
    one_line_error(run_cli(*args, "--out", run, "--resume", "--seed", "3"), "keeps the seed it began with")
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    one_line_error(run_cli(*args, "--out", a_file, "--max-steps", "1"), "is a file")
    out = run_cli(*args, "--out", run, "--max-steps", "1", "--seed", "3", "--overwrite")
    assert out.returncode == 0, out.stderr
    assert yaml.safe_load((run / "config.yaml").read_text())["train"]["seed"] == 3
    assert "1 steps" in out.stdout and "of training; the command took" in out.stdout
