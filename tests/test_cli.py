"""The command line as a user meets it: typed method options and method-config files, a run
repeated from its results folder, checkpoint show and set, plot, methods, missing extras, and list
options followed by a positional argument."""

import subprocess
import sys

import numpy as np
import pytest
import yaml
from conftest import one_line_error, run_cli

from selfvoxelo import geometry as g
from selfvoxelo.errors import ConfigError
from selfvoxelo.odometry.method_config import chosen_options, parse_assignment


def test_option_assignments_are_read_as_yaml_and_checked_per_method():
    assert parse_assignment("neighbors=20") == (None, "neighbors", 20)
    assert parse_assignment("cv+mapping.downsampling_m=0.4") == ("cv+mapping", "downsampling_m", 0.4)
    assert parse_assignment("init=constant-velocity") == (None, "init", "constant-velocity")
    assert parse_assignment("max_range_m=null") == (None, "max_range_m", None)
    options = chosen_options(["gicp", "cv+mapping"], ["neighbors=12", "cv+mapping.downsampling_m=0.4"])
    assert options == {"gicp": {"neighbors": 12}, "cv+mapping": {"neighbors": 12, "downsampling_m": 0.4}}
    with pytest.raises(ConfigError, match="method gicp: unknown option 'neighbours'"):
        chosen_options(["gicp", "kiss-icp"], ["neighbours=20"])
    with pytest.raises(ConfigError, match="method gicp: option neighbors: Input should be a valid integer"):
        chosen_options(["gicp"], ["neighbors=many"])
    with pytest.raises(ConfigError, match="--checkpoint: none of the methods gicp, kiss-icp takes it"):
        chosen_options(["gicp", "kiss-icp"], checkpoint="model.pt")
    with pytest.raises(ConfigError, match="method net is not among gicp"):
        chosen_options(["gicp"], ["net.refine_passes=1"])


def test_a_bad_option_is_one_line_and_a_run_repeats_from_its_config(sim_kitti, tmp_path):
    """An unknown option or a bad value fails before any sweep is read; a results folder's
    config.yaml holds every option as run, and `--method-config` with it repeats the trajectory."""
    common = ("--data", sim_kitti, "--sequence", "07", "--quiet")
    one_line_error(
        run_cli("odometry", *common, "--method", "gicp", "--option", "neighbours=20", "--out", tmp_path / "x"),
        "method gicp: unknown option 'neighbours'",
        "downsampling_m",
    )
    one_line_error(
        run_cli("odometry", *common, "--method", "gicp", "--option", "init=magic", "--out", tmp_path / "x"),
        "method gicp: option init: Input should be 'identity' or 'constant-velocity'",
    )
    assert not (tmp_path / "x").exists()
    options = ("--option", "neighbors=8", "--option", "downsampling_m=0.3")
    first = run_cli("odometry", *common, "--method", "cv+mapping", *options, "--out", tmp_path / "first")
    assert first.returncode == 0, first.stderr
    config = yaml.safe_load((tmp_path / "first" / "config.yaml").read_text())
    assert config["method"] == "cv+mapping" and config["options"]["neighbors"] == 8
    assert config["options"]["downsampling_m"] == 0.3 and config["options"]["window_keyframes"] == 30
    again = run_cli(
        "odometry", *common, "--method-config", tmp_path / "first" / "config.yaml", "--out", tmp_path / "again"
    )
    assert again.returncode == 0, again.stderr
    poses = [g.read_kitti_poses(tmp_path / run / "07.txt") for run in ("first", "again")]
    assert np.allclose(poses[0], poses[1], rtol=0, atol=1e-12)  # small_gicp's threads sum in any order
    default = run_cli("odometry", *common, "--method", "cv+mapping", "--out", tmp_path / "default")
    assert default.returncode == 0
    assert not np.allclose(g.read_kitti_poses(tmp_path / "default" / "07.txt"), poses[0], rtol=0, atol=1e-6)


def test_a_benchmark_folder_is_a_method_config_too(sim_kitti, tmp_path):
    common = ("benchmark", "--data", sim_kitti, "--sequences", "07", "--methods", "gicp", "icp-po2pl", "--quiet")
    options = ("--option", "max_iterations=7", "--option", "gicp.neighbors=9")
    out = run_cli(*common, *options, "--out", tmp_path / "a")
    assert out.returncode == 0, out.stderr
    methods = yaml.safe_load((tmp_path / "a" / "config.yaml").read_text())["methods"]
    assert methods["gicp"]["neighbors"] == 9 and methods["icp-po2pl"]["neighbors"] == 20
    assert methods["gicp"]["max_iterations"] == methods["icp-po2pl"]["max_iterations"] == 7
    again = run_cli(*common, "--method-config", tmp_path / "a" / "config.yaml", "--out", tmp_path / "b")
    assert again.returncode == 0, again.stderr
    for method in ("gicp", "icp-po2pl"):
        a, b = (g.read_kitti_poses(tmp_path / run / "runs" / method / "07" / "07.txt") for run in ("a", "b"))
        assert np.allclose(a, b, rtol=0, atol=1e-12)
    out = run_cli(
        "benchmark", "--data", sim_kitti, "--methods", "gicp", "--checkpoint", "m.pt", "--out", tmp_path / "c"
    )
    one_line_error(out, "--checkpoint: none of the methods gicp takes it")


def test_checkpoint_show_and_set(tmp_path):
    """`checkpoint show` prints the shipped model's inference settings and training runs; `set`
    changes inference settings only, and an architecture key is one line."""
    import shutil

    from selfvoxelo.model.checkpoint import load_checkpoint
    from selfvoxelo.zoo import shipped_model

    out = run_cli("checkpoint", "show", shipped_model())
    assert out.returncode == 0, out.stderr
    shown = yaml.safe_load(out.stdout)
    assert shown["inference"]["refine_passes"] == 3 and shown["inference"]["mirror_average"] is True
    assert shown["config"] == "small_sim_highways" and shown["steps"] == 2704
    assert [run["steps"] for run in shown["training_runs"]] == [3988, 4618, 3716, 2704]
    assert shown["training_runs"][-1]["teacher"].startswith("results/teacher_cv/poses")
    assert shown["architecture"]["model"]["encoder_channels"] == [8, 16, 32, 32]
    copy = shutil.copy(shipped_model(), tmp_path / "copy.pt")
    out = run_cli("checkpoint", "set", copy, "refine_passes=1", "inference.mirror_average=false")
    assert out.returncode == 0, out.stderr
    assert "refine_passes=1" in out.stdout and "mirror_average=False" in out.stdout
    inference = load_checkpoint(copy)["config"]["inference"]
    assert inference["refine_passes"] == 1 and inference["mirror_average"] is False
    one_line_error(run_cli("checkpoint", "set", copy, "fc_channels=64"), "fc_channels is not an inference setting")
    one_line_error(run_cli("checkpoint", "set", copy, "refine_passes=0"), "inference.refine_passes")
    one_line_error(run_cli("checkpoint", "show", tmp_path / "none.pt"), "none.pt: no such checkpoint file")


def test_plot_draws_runs_of_different_commands(sim_kitti, tmp_path):
    out = run_cli(
        "odometry", "--data", sim_kitti, "--sequence", "07", "--method", "gicp", "--out", tmp_path / "g", "--quiet"
    )
    assert out.returncode == 0, out.stderr
    png = tmp_path / "both.png"
    out = run_cli(
        "plot",
        "--data",
        sim_kitti,
        "--sequence",
        "07",
        "--out",
        png,
        f"gicp={tmp_path / 'g' / '07.txt'}",
        f"again={tmp_path / 'g' / '07.txt'}",
    )
    assert out.returncode == 0, out.stderr
    assert png.read_bytes()[:4] == b"\x89PNG" and f"wrote {png}" in out.stdout
    one_line_error(
        run_cli("plot", "--data", sim_kitti, "--sequence", "07", "--out", png, "gicp"), "expected NAME=POSES"
    )


def test_methods_lists_every_method_and_its_options():
    out = run_cli("methods")
    assert out.returncode == 0, out.stderr
    for name in ("net", "net+mapping", "cv+mapping", "gicp", "kiss-icp", "zero-motion"):
        assert f"\n{name}: " in f"\n{out.stdout}"
    assert "    neighbors = 20: points a normal or covariance is estimated from" in out.stdout
    assert "    refine_passes = 1: " in out.stdout  # net+mapping's plain reading


def test_a_list_option_may_be_followed_by_the_positional_argument(tmp_path):
    out = run_cli("simulate", "--sequences", "03", "04", "--frames", "2", "--agents", "0", tmp_path / "sim")
    assert out.returncode == 0, out.stderr
    assert sorted(p.name for p in (tmp_path / "sim" / "sequences").iterdir()) == ["03", "04"]
    out = run_cli("simulate", tmp_path / "sim2", "--sequences", "05", "06", "--frames", "2", "--agents", "0")
    assert out.returncode == 0, out.stderr
    assert sorted(p.name for p in (tmp_path / "sim2" / "sequences").iterdir()) == ["05", "06"]


def test_a_missing_extra_names_its_install(tmp_path):
    """Without the optional packages, the core still imports and each feature that needs one says
    which `pip install` brings it (the packages hidden from this interpreter)."""
    script = """
import sys
class Hide:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {"trimesh", "embreex", "kiss_icp", "rosbags", "tensorboard"}:
            raise ModuleNotFoundError(name)
sys.meta_path.insert(0, Hide())
from selfvoxelo.cli import main
sys.exit(main(sys.argv[1:]))
"""

    def hidden(*args):
        return subprocess.run([sys.executable, "-c", script, *map(str, args)], capture_output=True, text=True)

    one_line_error(hidden("simulate", tmp_path / "s", "--frames", "2"), "pip install 'selfvoxelo[sim]'")
    one_line_error(
        hidden("odometry", "--data", tmp_path, "--method", "kiss-icp", "--out", tmp_path / "o"),
        "method kiss-icp needs the kiss_icp package: pip install 'selfvoxelo[peers]'",
    )
    bag = tmp_path / "drive.bag"
    bag.write_bytes(b"\0" * 64)
    one_line_error(hidden("info", bag), "pip install 'selfvoxelo[bags]'")
    assert hidden("methods").returncode == 0


def test_options_that_would_do_nothing_are_refused(sim_kitti, tmp_path):
    """A GPU for methods that run on the CPU, a topic for a folder that is not a bag, a checkpoint
    for a classic method: each is one line, not a run that ignores it."""
    args = ["odometry", "--data", sim_kitti, "--sequence", "07", "--out", tmp_path / "run", "--quiet"]
    one_line_error(run_cli(*args, "--method", "gicp", "--device", "cuda"), "gicp run(s) on the CPU only")
    one_line_error(run_cli(*args, "--method", "gicp", "--topic", "/points"), "only a bag has topics")
    one_line_error(run_cli(*args, "--method", "kiss-icp", "--checkpoint", "m.pt"), "none of the methods kiss-icp")
    assert not (tmp_path / "run").exists()
