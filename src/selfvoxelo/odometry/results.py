"""A results folder for one method on one sequence: `NN.txt` (KITTI, camera-0 frame via Tr, so the
devkit scores it unchanged), `NN_tum.txt` (TUM, LiDAR frame), `timing.json`, `metrics.json` when
ground truth exists, `NN_trajectory.png`, and `config.yaml` with every setting used."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import yaml

from .. import __version__, atomic
from ..evaluation import SequenceScore, metrics_json, score_sequence
from ..evaluation.plots import LIDAR_PLANE, plot_trajectories
from ..geometry import lidar_to_camera, write_kitti_poses, write_tum_poses
from .pipeline import OdometryResult


def file_stem(name: str) -> str:
    """A sequence name usable as a file name (Apollo names are route/date paths)."""
    return name.strip("/").replace("/", "_")


def camera_frame(result: OdometryResult, poses: np.ndarray) -> np.ndarray:
    return lidar_to_camera(poses, result.sequence.lidar_to_camera)


def sequence_score(result: OdometryResult) -> SequenceScore | None:
    """The run scored in the camera frame, as the devkit scores KITTI files (None without ground truth)."""
    gt = result.ground_truth
    if gt is None:
        return None
    return score_sequence(result.sequence.name, camera_frame(result, gt), camera_frame(result, result.poses))


def score(result: OdometryResult) -> dict | None:
    """Metrics JSON (docs/file_formats.md) of one run."""
    scored = sequence_score(result)
    return None if scored is None else metrics_json([scored])


def timing(result: OdometryResult, device: str = "cpu", threads: int | None = None) -> dict:
    summary = result.timer.summary(device=device, threads=threads or torch.get_num_threads())
    summary["points_per_sweep"] = result.points_per_sweep
    summary["fallback_frames"] = [{"frame": f, "reason": r} for f, r in result.fallbacks]
    summary["counts"] = result.method.counts()
    return summary


def write_results(
    out: str | Path,
    result: OdometryResult,
    extra_config: dict | None = None,
    device: str = "cpu",
    threads: int | None = None,
) -> dict | None:
    """Write the folder; return the metrics (or None without ground truth)."""
    out = Path(out)
    stem = file_stem(result.sequence.name)
    write_kitti_poses(out / f"{stem}.txt", camera_frame(result, result.poses))
    write_tum_poses(out / f"{stem}_tum.txt", result.poses, result.timestamps)
    atomic.write_json(out / "timing.json", timing(result, device, threads))
    metrics = score(result)
    if metrics is not None:
        atomic.write_json(out / "metrics.json", metrics)
    plot_trajectories(
        out / f"{stem}_trajectory.png",
        result.ground_truth,
        {result.method.name: result.poses},
        title=f"{result.method.name} on {result.sequence.name} (LiDAR frame, top view)",
        plane=LIDAR_PLANE,
    )
    config = {
        "selfvoxelo": __version__,
        "sequence": result.sequence.name,
        "frames": [result.frames.start, result.frames.stop, result.frames.step],
        "method": result.method.name,
        "options": result.method.resolved_options(),
        "details": result.method.settings(),
        "runtime": {"device": device, "threads": threads or torch.get_num_threads()},
        "outputs": {
            f"{stem}.txt": "KITTI format, camera-0 frame (via Tr)",
            f"{stem}_tum.txt": "TUM format, LiDAR frame",
        },
        **(extra_config or {}),
    }
    atomic.write_text(out / "config.yaml", yaml.safe_dump(_plain(config), sort_keys=False))
    return metrics


def _plain(obj):
    """YAML-safe copy: tuples to lists, NumPy scalars to Python numbers, paths to strings."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj
