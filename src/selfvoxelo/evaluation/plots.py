"""Plots: top-down trajectories over the ground truth, and error against segment length (Fig. 3b)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .. import atomic  # noqa: E402

# KITTI camera-0 frame: x right, y down, z forward, so the ground plane is x-z (as the devkit plots).
CAMERA_PLANE = (0, 2)
LIDAR_PLANE = (0, 1)


def _save(fig, path: Path) -> None:
    atomic.write_with(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight"))
    plt.close(fig)


# An estimate that moves less than this is drawn as one marker where it ends.
STILL_M = 0.5


def plot_trajectories(
    path: str | Path,
    gt: np.ndarray | None,
    estimates: dict[str, np.ndarray],
    title: str = "",
    plane: tuple[int, int] = CAMERA_PLANE,
) -> None:
    """Top-down view of every estimate (name -> [N, 4, 4]) over the ground truth."""
    a, b = plane
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    if gt is not None:
        ax.plot(gt[:, a, 3], gt[:, b, 3], color="black", lw=2.0, label="ground truth")
        ax.plot(gt[0, a, 3], gt[0, b, 3], "ks", ms=6, label="start")
    for name, poses in estimates.items():
        x, y = poses[:, a, 3], poses[:, b, 3]
        if max(np.ptp(x), np.ptp(y)) < STILL_M:  # a line this short hides under the start marker
            ax.plot(x[-1], y[-1], "X", ms=11, mec="white", zorder=5, label=f"{name} (stays at the start)")
        else:
            ax.plot(x, y, lw=1.2, label=name)
    names = "xyz"
    ax.set_xlabel(f"{names[a]} [m]")
    ax.set_ylabel(f"{names[b]} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    _save(fig, Path(path))


def plot_errors_by_length(path: str | Path, by_length: dict[str, dict[str, dict]], title: str = "") -> None:
    """Translation (%) and rotation (deg/100 m) error against segment length, one line per method.

    `by_length` maps a method name to {length: {"t_rel", "r_rel", ...}}.
    """
    fig, (ax_t, ax_r) = plt.subplots(1, 2, figsize=(10, 4))
    for name, rows in by_length.items():
        lengths = sorted(float(L) for L in rows)
        keyed = {float(k): v for k, v in rows.items()}
        ax_t.plot(lengths, [keyed[L]["t_rel"] for L in lengths], "o-", label=name)
        ax_r.plot(lengths, [keyed[L]["r_rel"] for L in lengths], "o-", label=name)
    ax_t.set_ylabel("translation error [%]")
    ax_r.set_ylabel("rotation error [deg/100 m]")
    for ax in (ax_t, ax_r):
        ax.set_xlabel("path length [m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    _save(fig, Path(path))
