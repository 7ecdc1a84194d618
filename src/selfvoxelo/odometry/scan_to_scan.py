"""Classic scan-to-scan registration through small_gicp: point-to-point ICP, point-to-plane ICP
and GICP, each sweep against the one before it (the paper's classic two-frame baselines).

Each sweep is downsampled on a voxel grid, gets its normals / covariances and k-d tree once, and
is kept as the next sweep's target. The initial guess is the identity, as in the paper's table, or
the last motion (`init: constant-velocity`).
"""

from __future__ import annotations

from importlib.metadata import version as package_version

import numpy as np
import small_gicp
from pydantic import Field

from .method import (
    NOMINAL_INTERVAL_S,
    InitialGuess,
    MethodOptions,
    OdometryMethod,
    RegistrationFailed,
    Runtime,
    SweepUnusable,
    initial_guess,
    register_method,
)
from .timing import StageTimer

SMALL_GICP_TYPES = {"icp-po2po": "ICP", "icp-po2pl": "PLANE_ICP", "gicp": "GICP"}
SUMMARIES = {
    "icp-po2po": "point-to-point ICP, scan to scan (small_gicp)",
    "icp-po2pl": "point-to-plane ICP, scan to scan (small_gicp)",
    "gicp": "generalized ICP, scan to scan (small_gicp)",
}


class ScanToScanOptions(MethodOptions):
    downsampling_m: float = Field(0.25, gt=0.0, description="voxel grid each sweep is downsampled on")
    neighbors: int = Field(20, ge=3, description="points a normal or covariance is estimated from")
    max_correspondence_distance_m: float = Field(2.0, gt=0.0, description="farther matches are left out")
    max_iterations: int = Field(50, ge=1, description="iterations of the solver")
    init: InitialGuess = Field(
        "identity", description="initial guess: the identity (the paper's table) or the last motion"
    )
    min_points: int = Field(100, ge=1, description="fewer points or inliers than this is a failed registration")


class ScanToScan(OdometryMethod):
    def __init__(self, name: str, options: ScanToScanOptions, runtime: Runtime):
        super().__init__(options, runtime)
        self.name = name
        self.registration_type = SMALL_GICP_TYPES[name]
        self._target = None

    def settings(self) -> dict:
        return {"library": f"small_gicp {package_version('small_gicp')}", "registration_type": self.registration_type}

    def reset(self) -> None:
        self._target = None

    def _prepare(self, points: np.ndarray, timer: StageTimer):
        o, threads = self.options, self.runtime.threads
        with timer.stage("voxelize"):
            cloud = small_gicp.voxelgrid_sampling(points[:, :3].astype(np.float64), o.downsampling_m, threads)
        if cloud.size() < o.min_points:
            raise SweepUnusable(
                f"only {cloud.size()} points after {o.downsampling_m} m downsampling (need {o.min_points})"
            )
        with timer.stage("features"):
            tree = small_gicp.KdTree(cloud, threads)
            if self.registration_type == "PLANE_ICP":
                small_gicp.estimate_normals(cloud, tree, o.neighbors, threads)
            elif self.registration_type == "GICP":
                small_gicp.estimate_covariances(cloud, tree, o.neighbors, threads)
        return cloud, tree

    def register(
        self,
        points: np.ndarray,
        timer: StageTimer,
        prior: np.ndarray | None = None,
        interval_s: float = NOMINAL_INTERVAL_S,
    ) -> np.ndarray | None:
        source = self._prepare(points, timer)
        target, self._target = self._target, source
        if target is None:
            return None
        o = self.options
        guess = initial_guess(o.init, prior)
        with timer.stage("registration"):
            result = small_gicp.align(
                target[0],
                source[0],
                target[1],
                guess,
                registration_type=self.registration_type,
                max_correspondence_distance=o.max_correspondence_distance_m,
                num_threads=self.runtime.threads,
                max_iterations=o.max_iterations,
            )
        motion = np.asarray(result.T_target_source)
        if result.num_inliers < o.min_points or not np.all(np.isfinite(motion)):
            raise RegistrationFailed(
                f"{self.name}: only {result.num_inliers} correspondences within {o.max_correspondence_distance_m} m"
            )
        return motion


for _name in SMALL_GICP_TYPES:
    register_method(_name, ScanToScanOptions, SUMMARIES[_name])(
        lambda options, runtime, _n=_name: ScanToScan(_n, options, runtime)
    )
