"""Bird's-eye pictures of sweeps: points rasterised top-down, coloured by height or reflectance,
with the trajectory drawn in the sweep's frame.

Points are drawn as pixels (the highest point wins a pixel), which keeps PNGs small and fast to
draw for 120k-point sweeps, and several sweeps share one scale and colouring side by side.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .. import atomic  # noqa: E402
from ..errors import ConfigError  # noqa: E402

SENSOR_HEIGHT = 1.73  # KITTI's: heights are drawn above the ground under the sensor
COLOURINGS = {
    "height": ("viridis", (-0.5, 4.5), "height above the ground (z + 1.73 m) [m]"),
    "reflectance": ("inferno", (0.0, 0.7), "reflectance"),
}


@dataclass
class Panel:
    points: np.ndarray  # [N, >=4] in the sweep's LiDAR frame
    title: str = ""
    trajectory: np.ndarray | None = None  # [M, 4, 4] poses in the sweep's frame


def raster(points: np.ndarray, extent: float, resolution: float, colour_by: str) -> np.ndarray:
    """[H, W] image of values (NaN where no point) over [-extent, extent]^2; x up, y left."""
    if colour_by not in COLOURINGS:
        raise ConfigError(f"--color: unknown colouring '{colour_by}' (choose from {', '.join(COLOURINGS)})")
    size = int(np.ceil(2 * extent / resolution))
    x, y = points[:, 0], points[:, 1]
    value = points[:, 2] + SENSOR_HEIGHT if colour_by == "height" else points[:, 3]
    row = np.floor((extent - x) / resolution).astype(np.int64)  # forward is up
    col = np.floor((extent - y) / resolution).astype(np.int64)  # left is left
    inside = (row >= 0) & (row < size) & (col >= 0) & (col < size)
    row, col, z, value = row[inside], col[inside], points[inside, 2], value[inside]
    order = np.argsort(z, kind="stable")  # the last write wins: the highest point of each pixel
    image = np.full((size, size), np.nan)
    image[row[order], col[order]] = value[order]
    return image


def render(
    path: str | Path,
    panels: list[Panel],
    colour_by: str = "height",
    extent: float = 50.0,
    resolution: float = 0.1,
    dpi: int = 100,
) -> None:
    """Write a PNG with one bird's-eye panel per sweep, all at the same scale and colours."""
    cmap_name, limits, label = COLOURINGS.get(colour_by, (None, None, None))
    if cmap_name is None:
        raise ConfigError(f"--color: unknown colouring '{colour_by}' (choose from {', '.join(COLOURINGS)})")
    cmap = plt.get_cmap(cmap_name).copy()
    cmap.set_bad("black")
    pixels = int(np.ceil(2 * extent / resolution))
    inches = pixels / dpi
    fig, axes = plt.subplots(1, len(panels), figsize=(inches * len(panels) + 1.2, inches + 0.6), squeeze=False)
    image = None
    for ax, panel in zip(axes[0], panels):
        grid = raster(panel.points, extent, resolution, colour_by)
        image = ax.imshow(
            grid,
            cmap=cmap,
            vmin=limits[0],
            vmax=limits[1],
            interpolation="nearest",
            extent=(extent, -extent, -extent, extent),
        )
        if panel.trajectory is not None and len(panel.trajectory):
            ax.plot(panel.trajectory[:, 1, 3], panel.trajectory[:, 0, 3], color="red", lw=1.0, label="trajectory")
            ax.plot(0, 0, marker="^", color="red", ms=5)
        ax.set_xlim(extent, -extent)
        ax.set_ylim(-extent, extent)
        ax.set_title(panel.title, fontsize=9)
        ax.set_xlabel("y (left) [m]", fontsize=8)
        ax.set_ylabel("x (forward) [m]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_facecolor("black")
    bar = fig.colorbar(image, ax=axes[0].tolist(), fraction=0.025, pad=0.01)
    bar.set_label(label, fontsize=8)
    bar.ax.tick_params(labelsize=7)
    atomic.write_with(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight"))
    plt.close(fig)
