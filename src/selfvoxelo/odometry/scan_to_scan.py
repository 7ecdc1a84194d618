"""Classic scan-to-scan registration through small_gicp: point-to-point ICP, point-to-plane ICP
and GICP, each sweep against the one before it (the paper's classic two-frame baselines).

Each sweep is downsampled on a voxel grid, gets its normals / covariances and k-d tree once, and
is kept as the next sweep's target. The initial guess is the identity, as in the paper's table, or
the last motion (`init="constant-velocity"`).
"""

from __future__ import annotations

from importlib.metadata import version as package_version

import numpy as np
import small_gicp

from ..errors import ConfigError
from .method import NOMINAL_INTERVAL_S, OdometryMethod, RegistrationFailed, register_method
from .timing import StageTimer

SMALL_GICP_TYPES = {"icp-po2po": "ICP", "icp-po2pl": "PLANE_ICP", "gicp": "GICP"}


class ScanToScan(OdometryMethod):
    def __init__(
        self,
        name: str,
        downsampling: float = 0.25,
        neighbors: int = 20,
        max_correspondence_distance: float = 2.0,
        max_iterations: int = 50,
        init: str = "identity",
        min_points: int = 100,
        threads: int = 2,
        **_ignored,
    ):
        if init not in ("identity", "constant-velocity"):
            raise ConfigError(f"--init must be identity or constant-velocity, not {init!r}")
        self.name = name
        self.registration_type = SMALL_GICP_TYPES[name]
        self.downsampling = downsampling
        self.neighbors = neighbors
        self.max_correspondence_distance = max_correspondence_distance
        self.max_iterations = max_iterations
        self.init = init
        self.min_points = min_points
        self.threads = threads
        self._target = None

    def settings(self) -> dict:
        return {
            "library": f"small_gicp {package_version('small_gicp')}",
            "registration_type": self.registration_type,
            "downsampling_m": self.downsampling,
            "neighbors": self.neighbors,
            "max_correspondence_distance_m": self.max_correspondence_distance,
            "max_iterations": self.max_iterations,
            "init": self.init,
            "min_points": self.min_points,
            "threads": self.threads,
        }

    def reset(self) -> None:
        self._target = None

    def _prepare(self, points: np.ndarray, timer: StageTimer):
        with timer.stage("voxelize"):
            cloud = small_gicp.voxelgrid_sampling(points[:, :3].astype(np.float64), self.downsampling, self.threads)
        if cloud.size() < self.min_points:
            raise RegistrationFailed(
                f"only {cloud.size()} points after {self.downsampling} m downsampling (need {self.min_points})"
            )
        with timer.stage("features"):
            tree = small_gicp.KdTree(cloud, self.threads)
            if self.registration_type == "PLANE_ICP":
                small_gicp.estimate_normals(cloud, tree, self.neighbors, self.threads)
            elif self.registration_type == "GICP":
                small_gicp.estimate_covariances(cloud, tree, self.neighbors, self.threads)
        return cloud, tree

    def register(
        self,
        points: np.ndarray,
        timer: StageTimer,
        prior: np.ndarray | None = None,
        interval_s: float = NOMINAL_INTERVAL_S,
    ) -> np.ndarray | None:
        try:
            source = self._prepare(points, timer)
        except RegistrationFailed:
            self._target = None  # the next sweep has nothing sound to register against
            raise
        target, self._target = self._target, source
        if target is None:
            return None
        guess = prior if (self.init == "constant-velocity" and prior is not None) else np.eye(4)
        with timer.stage("regression"):
            result = small_gicp.align(
                target[0],
                source[0],
                target[1],
                guess,
                registration_type=self.registration_type,
                max_correspondence_distance=self.max_correspondence_distance,
                num_threads=self.threads,
                max_iterations=self.max_iterations,
            )
        motion = np.asarray(result.T_target_source)
        if result.num_inliers < self.min_points or not np.all(np.isfinite(motion)):
            raise RegistrationFailed(
                f"{self.name}: only {result.num_inliers} correspondences within {self.max_correspondence_distance} m"
            )
        return motion


for _name in SMALL_GICP_TYPES:
    register_method(_name)(lambda _n=_name, **kw: ScanToScan(_n, **kw))
