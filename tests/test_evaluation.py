import json

import numpy as np
import pytest
from conftest import run_cli, shared_path

from selfvoxelo import geometry as g
from selfvoxelo.errors import DataError, SelfVoxeLOError
from selfvoxelo.evaluation import (
    absolute_trajectory_error,
    format_table,
    metrics_json,
    relative_pose_errors,
    score_directories,
    score_sequence,
    segment_errors,
)

# Figures of the official devkit (evaluate_odometry.cpp) for IMLS-SLAM's published trajectories.
DEVKIT_IMLS = {"00": (0.5034, 0.1776, 3283), "05": (0.3190, 0.1343, 1806), "08": (0.7994, 0.1777, 2813)}


@pytest.mark.real_kitti
@pytest.mark.parametrize("seq", sorted(DEVKIT_IMLS))
def test_reproduces_devkit_on_imls(seq):
    gt = g.read_kitti_poses(shared_path("kitti_poses", f"{seq}.txt"))
    est = g.read_kitti_poses(shared_path("reference_results", "IMLS", f"{seq}.txt"))
    summary = segment_errors(gt, est).summary()
    t_rel, r_rel, segments = DEVKIT_IMLS[seq]
    assert summary["segments"] == segments
    assert summary["t_rel"] == pytest.approx(t_rel, abs=5e-4)
    assert summary["r_rel"] == pytest.approx(r_rel, abs=5e-4)


@pytest.mark.real_kitti
def test_pooled_figure_is_mean_over_all_segments():
    gt_dir = shared_path("kitti_poses")
    scores = score_directories(gt_dir, shared_path("reference_results", "IMLS"), ["00", "05", "08"])
    metrics = metrics_json(scores)
    counts = [metrics["sequences"][s]["segments"] for s in ("00", "05", "08")]
    assert metrics["all"]["segments"] == sum(counts)
    weighted = sum(metrics["sequences"][s]["t_rel"] * n for s, n in zip(("00", "05", "08"), counts)) / sum(counts)
    assert metrics["all"]["t_rel"] == pytest.approx(weighted, rel=1e-9)


def straight_line(n, step=1.0):
    return g.make_pose(np.tile(np.eye(3), (n, 1, 1)), np.stack([np.arange(n) * step, np.zeros(n), np.zeros(n)], 1))


def devkit_segments(n, step=1.0):
    """(first, length, frames spanned) of every devkit segment of a straight line, by hand:
    a segment of length L ends at the first frame whose path exceeds first + L."""
    out = []
    for first in range(0, n, 10):
        for L in range(100, 900, 100):
            span = int(np.floor(L / step + 1e-9)) + 1
            if first + span < n:
                out.append((first, L, span))
    return out


def test_scale_drift_by_the_devkit_definition():
    gt = straight_line(1000)
    est = straight_line(1000, step=1.02)  # 2 % too long everywhere
    s = segment_errors(gt, est).summary()
    # The error over a segment is 2 % of the distance it spans, divided by its nominal length L.
    expected = np.mean([0.02 * span / L for _, L, span in devkit_segments(1000)]) * 100
    assert s["segments"] == len(devkit_segments(1000))
    assert s["t_rel"] == pytest.approx(expected, rel=1e-9)
    assert s["r_rel"] == pytest.approx(0.0, abs=1e-6)


def test_segment_definition_by_hand():
    gt = straight_line(901, step=0.7)
    errs = segment_errors(gt, gt.copy())
    expected = devkit_segments(901, step=0.7)
    assert len(errs) == len(expected)
    assert sorted(zip(errs.first_frame.tolist(), errs.length.tolist())) == sorted((f, float(L)) for f, L, _ in expected)


def test_constant_yaw_drift():
    n = 500
    gt = straight_line(n)
    # The estimate turns 0.01 deg a metre: r_rel = 1 deg per 100 m on every segment.
    yaw = np.radians(0.01)
    rel = g.make_pose(g.so3_exp(np.array([0, 0, yaw])), np.array([1.0, 0, 0]))
    est = g.accumulate(np.tile(rel, (n - 1, 1, 1)))
    s = segment_errors(gt, est).summary()
    expected = np.mean([span / L for _, L, span in devkit_segments(n)])
    assert s["r_rel"] == pytest.approx(expected, rel=2e-3)


def test_ate_and_rpe():
    gt = straight_line(50)
    shifted = gt.copy()
    shifted[:, 1, 3] += 0.5  # a constant offset: aligned ATE 0, raw ATE 0.5
    assert absolute_trajectory_error(gt, shifted, align=True) == pytest.approx(0.0, abs=1e-9)
    assert absolute_trajectory_error(gt, shifted, align=False) == pytest.approx(0.5)
    est = straight_line(50, step=1.1)
    t, r = relative_pose_errors(gt, est)
    assert np.allclose(t, 0.1) and np.allclose(r, 0.0, atol=1e-6)


def test_bad_trajectories(tmp_path):
    gt = straight_line(30)
    with pytest.raises(SelfVoxeLOError, match="estimate has 29 poses but the ground truth has 30"):
        score_sequence("07", gt, gt[:-1])
    nan = gt.copy()
    nan[5, 0, 3] = np.nan
    with pytest.raises(SelfVoxeLOError, match="holds NaN"):
        score_sequence("07", gt, nan)
    bad = tmp_path / "bad.txt"
    bad.write_text("1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(DataError, match=r"bad\.txt: line 1 has 11 numbers, expected 12"):
        g.read_kitti_poses(bad)
    bad.write_text("1 0 0 nan 0 1 0 0 0 0 1 0\n")
    with pytest.raises(DataError, match="line 1 holds NaN or inf"):
        g.read_kitti_poses(bad)


def test_a_sequence_too_short_for_segments_writes_null_not_nan(tmp_path):
    """Under 100 m there is no segment and no t_rel: the metrics file says null (strict JSON),
    where Python's default would write a bare NaN that jq and JavaScript refuse."""
    gt_dir, est_dir = tmp_path / "gt", tmp_path / "est"
    g.write_kitti_poses(gt_dir / "04.txt", straight_line(20))
    g.write_kitti_poses(est_dir / "04.txt", straight_line(20, step=1.01))
    out = run_cli(
        "evaluate",
        "--gt-dir",
        str(gt_dir),
        "--est-dir",
        str(est_dir),
        "--sequences",
        "04",
        "--json",
        str(tmp_path / "m.json"),
    )
    assert out.returncode == 0, out.stderr

    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")

    metrics = json.loads((tmp_path / "m.json").read_text(), parse_constant=refuse)
    assert metrics["sequences"]["04"]["segments"] == 0
    assert metrics["sequences"]["04"]["t_rel"] is None and metrics["all"]["t_rel"] is None


def test_evaluate_cli(tmp_path):
    gt_dir, est_dir = tmp_path / "gt", tmp_path / "est"
    gt = straight_line(300)
    g.write_kitti_poses(gt_dir / "04.txt", gt)
    g.write_kitti_poses(est_dir / "04.txt", straight_line(300, step=1.01))
    out = run_cli(
        "evaluate",
        "--gt-dir",
        str(gt_dir),
        "--est-dir",
        str(est_dir),
        "--sequences",
        "04",
        "--json",
        str(tmp_path / "m.json"),
        "--plots",
        str(tmp_path / "plots"),
    )
    assert out.returncode == 0, out.stderr
    metrics = json.loads((tmp_path / "m.json").read_text())
    expected = np.mean([0.01 * span / L for _, L, span in devkit_segments(300)]) * 100
    assert metrics["sequences"]["04"]["t_rel"] == pytest.approx(expected, rel=1e-9)
    assert f"{expected:.4f}" in out.stdout
    assert set(metrics["all"]) >= {"t_rel", "r_rel", "segments"}
    assert (tmp_path / "plots" / "04_trajectory.png").stat().st_size > 1000
    # An estimate shorter than the ground truth: one line, non-zero exit, no traceback.
    g.write_kitti_poses(est_dir / "04.txt", straight_line(299))
    out = run_cli("evaluate", "--gt-dir", str(gt_dir), "--est-dir", str(est_dir))
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "Traceback" not in out.stderr
    assert "04.txt" in out.stderr and "299 poses" in out.stderr


def test_cli_bad_dataset_path_one_line(tmp_path):
    (tmp_path / "x.bin").write_bytes(b"\0" * 17)
    out = run_cli("info", str(tmp_path))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert (
        out.stderr.strip()
        == f"error: {tmp_path / 'x.bin'}: size 17 bytes is not a multiple of 16 (4 float32 per point): "
        "truncated or not a KITTI .bin"
    )


def test_an_estimate_that_stands_still_is_drawn_as_a_marker(tmp_path, monkeypatch):
    """A zero-motion run is a point under the start marker; it is drawn as a marker above it."""
    from selfvoxelo.evaluation import plots

    drawn = {}
    monkeypatch.setattr(plots, "_save", lambda fig, path: drawn.update(fig=fig))
    gt = np.stack([g.make_pose(np.eye(3), [i, 0.0, 0.0]) for i in range(20)])
    still = np.stack([np.eye(4)] * 20)
    plots.plot_trajectories(tmp_path / "t.png", gt, {"zero-motion": still, "moving": gt}, plane=(0, 1))
    lines = {line.get_label(): line for line in drawn["fig"].axes[0].get_lines()}
    marker = lines["zero-motion (stays at the start)"]
    assert marker.get_marker() == "X" and marker.get_zorder() > lines["start"].get_zorder()
    assert len(lines["moving"].get_xdata()) == 20


def test_without_a_100_m_segment_the_table_says_to_read_ate_and_rpe():
    gt = np.stack([g.make_pose(np.eye(3), [0.5 * i, 0.0, 0.0]) for i in range(40)])
    metrics = metrics_json([score_sequence("07", gt, gt)])
    assert metrics["sequences"]["07"]["path_m"] == pytest.approx(19.5)
    table = format_table(metrics)
    assert "t_rel and r_rel need a path of at least 100 m, which 07 (20 m) lacks: read ATE and RPE" in table
    long = np.stack([g.make_pose(np.eye(3), [1.0 * i, 0.0, 0.0]) for i in range(200)])
    assert "need a path" not in format_table(metrics_json([score_sequence("00", long, long)]))
