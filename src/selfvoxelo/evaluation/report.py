"""Scoring whole sequences: the metrics JSON of docs/file_formats.md and the printed table.

`{"sequences": {"07": {"t_rel", "r_rel", "segments", "ate", ...}}, "all": {"t_rel", "r_rel", "segments"}}`
with t_rel in %, r_rel in deg/100 m, ate in metres (after SE(3) alignment); `all` pools every
segment of every sequence, as the devkit's stats.txt does.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError, SelfVoxeLOError
from ..geometry import read_kitti_poses
from .kitti_metric import SEGMENT_LENGTHS, SegmentErrors, check_trajectories, segment_errors
from .trajectory_errors import absolute_trajectory_error, relative_pose_errors


@dataclass
class SequenceScore:
    name: str
    segments: SegmentErrors
    ate: float
    rpe_m: np.ndarray
    rpe_deg: np.ndarray
    gt: np.ndarray
    est: np.ndarray

    def to_dict(self) -> dict:
        out = self.segments.summary()
        out["ate"] = self.ate
        out["rpe_m"] = float(self.rpe_m.mean()) if len(self.rpe_m) else float("nan")
        out["rpe_deg"] = float(self.rpe_deg.mean()) if len(self.rpe_deg) else float("nan")
        out["frames"] = len(self.gt)
        out["path_m"] = float(np.linalg.norm(np.diff(self.gt[:, :3, 3], axis=0), axis=1).sum())
        out["by_length"] = {f"{int(L)}": v for L, v in self.segments.by_length().items()}
        return out


def score_sequence(name: str, gt: np.ndarray, est: np.ndarray) -> SequenceScore:
    """Every figure for one sequence; `gt` and `est` [N, 4, 4] in the same frame."""
    check_trajectories(gt, est, name)
    rpe_m, rpe_deg = relative_pose_errors(gt, est)
    return SequenceScore(name, segment_errors(gt, est), absolute_trajectory_error(gt, est), rpe_m, rpe_deg, gt, est)


def metrics_json(scores: list[SequenceScore]) -> dict:
    pooled = SegmentErrors.concatenate([s.segments for s in scores])
    return {"sequences": {s.name: s.to_dict() for s in scores}, "all": pooled.summary()}


def find_sequences(est_dir: Path) -> list[str]:
    return sorted(p.stem for p in Path(est_dir).glob("*.txt") if p.stem.isdigit())


def score_directories(
    gt_dir: str | Path, est_dir: str | Path, sequences: list[str] | None = None
) -> list[SequenceScore]:
    """Score `est_dir/NN.txt` against `gt_dir/NN.txt` (KITTI format) for each sequence."""
    gt_dir, est_dir = Path(gt_dir), Path(est_dir)
    for folder in (gt_dir, est_dir):
        if not folder.is_dir():
            raise DataError(folder, "no such folder")
    if not sequences:
        sequences = [s for s in find_sequences(est_dir) if (gt_dir / f"{s}.txt").is_file()]
        if not sequences:
            raise DataError(est_dir, f"holds no NN.txt trajectory with a ground truth in {gt_dir}")
    scores = []
    for name in sequences:
        name = f"{int(name):02d}" if str(name).isdigit() else str(name)
        gt = read_kitti_poses(gt_dir / f"{name}.txt")
        est_path = est_dir / f"{name}.txt"
        est = read_kitti_poses(est_path)
        try:
            scores.append(score_sequence(name, gt, est))
        except SelfVoxeLOError as exc:
            raise DataError(est_path, str(exc).split(": ", 1)[-1]) from None
    return scores


def format_figure(value: float | None, digits: int = 4) -> str:
    """A table cell: "-" for a figure that could not be computed (None, as JSON has it, or NaN)."""
    return "-" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def format_table(metrics: dict) -> str:
    """Fixed-width text table: one row per sequence and the pooled row."""
    header = (
        f"{'seq':>6} {'frames':>7} {'t_rel %':>9} {'r_rel deg/100m':>15} {'segments':>9} {'ATE m':>9} "
        f"{'RPE m':>8} {'RPE deg':>8}"
    )
    lines = [header, "-" * len(header)]
    for name, m in metrics["sequences"].items():
        lines.append(
            f"{name:>6} {m['frames']:>7d} {format_figure(m['t_rel']):>9} {format_figure(m['r_rel']):>15} "
            f"{m['segments']:>9d} "
            f"{format_figure(m['ate'], 3):>9} {format_figure(m['rpe_m']):>8} {format_figure(m['rpe_deg']):>8}"
        )
    a = metrics["all"]
    lines.append("-" * len(header))
    lines.append(
        f"{'all':>6} {'':>7} {format_figure(a['t_rel']):>9} {format_figure(a['r_rel']):>15} {a['segments']:>9d}"
    )
    note = no_segment_note(metrics["sequences"])
    return "\n".join(lines + ([note] if note else []))


def no_segment_note(sequences: dict[str, dict]) -> str | None:
    """Why t_rel and r_rel are blank for sequences without a 100 m segment, or None if none is."""
    short = [f"{name} ({m['path_m']:.0f} m)" for name, m in sequences.items() if not m["segments"] and "path_m" in m]
    if not short:
        return None
    return (
        f"t_rel and r_rel need a path of at least {SEGMENT_LENGTHS[0]:.0f} m, which {', '.join(short)} "
        "lacks: read ATE and RPE there"
    )
