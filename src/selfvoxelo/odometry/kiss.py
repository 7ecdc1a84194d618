"""KISS-ICP (the pip package, the `[peers]` extra) with its own defaults and its own local map, and
the base of its forks (genz.py); we read their poses.

Run as its authors run it: on raw sweeps it deskews them itself, from per-point times (here from
the azimuth, in KISS-ICP's [0, 1] of the revolution); KITTI's compensated sweeps get no times, as
KISS-ICP's own KITTI loader gives none. Its KITTI-only vertical-angle correction is the KITTI
loader's `vertical_correction_deg` here, so that every method can read the same points.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from ..extras import require
from .deskew import SWEEP_PERIOD_S
from .method import NOMINAL_INTERVAL_S, DeskewOptions, OdometryMethod, Runtime, SweepUnusable, register_method
from .timing import StageTimer

# Fewer occupied voxels of KISS-ICP's map grid than this, and KISS-ICP returns a guess as a result.
MIN_MAP_VOXELS = 100


class KissIcpOptions(DeskewOptions):
    max_range_m: float | None = Field(
        None,
        gt=0.0,
        description="points farther than this are dropped (None: KISS-ICP's 100 m); the map's voxel "
        "is a hundredth of it",
    )


class KissFamilyMethod(OdometryMethod):
    """KISS-ICP or a fork of it (same Python face: `register_frame(points, times)`, `last_pose`)
    with its own local map; it deskews raw sweeps itself. A subclass names its package and builds
    the peer and its config."""

    deskews_itself = True
    package = ""  # the module, which the `[peers]` extra installs

    def __init__(self, options: DeskewOptions, runtime: Runtime):
        super().__init__(options, runtime)
        require(self.package, "peers", f"method {self.name}")
        self.reset()

    def _config(self):
        raise NotImplementedError

    def _peer(self, config):
        raise NotImplementedError

    def reset(self) -> None:
        config = self._config()
        self._odometry = self._peer(config)
        self._voxel_m = float(config.mapping.voxel_size)
        self._seen = False

    def register(
        self,
        points: np.ndarray,
        timer: StageTimer,
        prior: np.ndarray | None = None,
        interval_s: float = NOMINAL_INTERVAL_S,
        times: np.ndarray | None = None,
    ) -> np.ndarray | None:
        xyz = self._usable_points(points)
        before = self._odometry.last_pose.copy()
        with timer.stage("registration"):
            self._odometry.register_frame(xyz, revolution_share(times))
        if not self._seen:
            self._seen = True
            return None
        return np.linalg.inv(before) @ self._odometry.last_pose

    def _usable_points(self, points: np.ndarray) -> np.ndarray:
        """The sweep's xyz as float64, or SweepUnusable where it occupies too few of the map's
        voxels. Checked before the peer sees the sweep, so its map stays as it was."""
        import small_gicp

        xyz = points[:, :3].astype(np.float64)
        voxels = small_gicp.voxelgrid_sampling(xyz, self._voxel_m, self.runtime.threads).size()
        if voxels < MIN_MAP_VOXELS:
            raise SweepUnusable(f"only {voxels} occupied {self._voxel_m:g} m voxels (need {MIN_MAP_VOXELS})")
        return xyz


def revolution_share(times: np.ndarray | None) -> np.ndarray:
    """Point times (seconds from the sweep's reference) as KISS-ICP and its forks take them: the
    share of the revolution in [0, 1], 0.5 at the reference; empty where the sweep has none."""
    if times is None:
        return np.empty(0)
    return np.clip(times / SWEEP_PERIOD_S + 0.5, 0.0, 1.0).astype(np.float64)


@register_method("kiss-icp", KissIcpOptions, "KISS-ICP with its own defaults and map (the kiss-icp package)")
class KissIcpMethod(KissFamilyMethod):
    name = "kiss-icp"
    package = "kiss_icp"

    def _config(self):
        from kiss_icp.config import KISSConfig
        from kiss_icp.config.parser import load_config

        config = load_config(None)
        config.data.deskew = self.options.deskew
        max_range = self.options.max_range_m
        if max_range is not None:
            data = {**config.data.model_dump(), "max_range": max_range}
            config = KISSConfig(**{**config.model_dump(), "data": data})
            config.mapping.voxel_size = float(max_range / 100.0)
        config.registration.max_num_threads = self.runtime.threads
        return config

    def _peer(self, config):
        from kiss_icp.kiss_icp import KissICP

        return KissICP(config)

    def settings(self) -> dict:
        from importlib.metadata import version

        return {"library": f"kiss-icp {version('kiss-icp')}", "kiss_icp_config": self._config().model_dump()}

    def correct(self, motion: np.ndarray) -> None:
        # Re-anchor KISS-ICP's pose on the pipeline's fallback so its next guess starts there.
        previous = self._odometry.last_pose @ np.linalg.inv(self._odometry.last_delta)
        self._odometry.last_pose = previous @ motion
        self._odometry.last_delta = motion
