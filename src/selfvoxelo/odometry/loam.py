"""LOAM (Zhang and Singh, RSS 2014) without and with its mapping stage: `loam`, `loam+mapping`.

`loam` is LOAM's odometry: each sweep's edge and planar points (loam_features.py) registered to the
previous sweep's, point to line and point to plane, scan to scan at the sweep rate, started from the
last motion as LOAM starts it (`init: identity` for the paper's two-frame protocol). `loam+mapping`
refines each odometry pose against a map of the features of every sweep so far within
`map_radius_m`, kept on voxel grids (A-LOAM's 0.4 m and 0.8 m), each sweep's features added at its
refined pose. Written here in NumPy and SciPy after the paper and A-LOAM (no LOAM installs from the
registries); A-LOAM's thresholds are kept where the paper gives none. LOAM's own deskewing is the
pipeline's, with the last motion, like every method's here.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Literal

import numpy as np
from pydantic import Field

from ..errors import log
from ..geometry import inverse_pose
from .constant_velocity import constant_velocity
from .loam_features import Features, FeatureSettings, downsample, extract_features
from .loam_solver import Target, map_correspondences, ring_correspondences, solve
from .method import (
    NOMINAL_INTERVAL_S,
    DeskewOptions,
    InitialGuess,
    OdometryMethod,
    RegistrationFailed,
    Runtime,
    SweepUnusable,
    initial_guess,
    register_method,
)
from .timing import StageTimer


class LoamOptions(DeskewOptions):
    rings: Literal["order", "elevation"] = Field(
        "order",
        description="how a point's ring is found: the point order (KITTI's files, the simulator's) or the "
        "nearest HDL-64E laser elevation",
    )
    sectors: int = Field(6, ge=1, description="equal parts of each ring that choose their own features")
    edge_threshold: float = Field(0.1, gt=0.0, description="smoothness above which a point may be an edge (m^2)")
    edges_per_sector: int = Field(2, ge=1, description="sharpest edges of a sector the sweep registers")
    less_sharp_per_sector: int = Field(20, ge=1, description="edges of a sector the next sweep registers to")
    planes_per_sector: int = Field(4, ge=1, description="smoothest planar points of a sector the sweep registers")
    exclude_unreliable: bool = Field(
        True,
        description="drop LOAM's unreliable points (beside a depth jump, on a surface along the beam) from "
        "the features, as its paper does; A-LOAM keeps them",
    )
    rounds: int = Field(4, ge=1, description="times the matches are found again")
    iterations: int = Field(4, ge=1, description="Gauss-Newton steps on each round's matches")
    huber_m: float = Field(0.1, gt=0.0, description="distances beyond this weigh less (Huber)")
    init: InitialGuess = Field(
        "constant-velocity", description="initial guess: the last motion (LOAM's) or the identity (two-frame)"
    )
    min_edges: int = Field(10, ge=0, description="a sweep with fewer edges is unusable")
    min_planes: int = Field(50, ge=0, description="a sweep with fewer planar points is unusable")
    min_matches: int = Field(50, ge=1, description="fewer matched features: a failed registration")


class LoamMappingOptions(LoamOptions):
    map_edge_voxel_m: float = Field(0.4, gt=0.0, description="voxel of the edge map and of the sweep's edges")
    map_plane_voxel_m: float = Field(0.8, gt=0.0, description="voxel of the planar map and of the sweep's planes")
    map_radius_m: float = Field(100.0, gt=0.0, description="map features farther from the sensor are dropped")
    map_rounds: int = Field(2, ge=1, description="times the map matches are found again")
    map_iterations: int = Field(4, ge=1, description="Gauss-Newton steps on each round's map matches")


@register_method("loam", LoamOptions, "LOAM's feature odometry, scan to scan (edges and planes)")
class LoamOdometry(OdometryMethod):
    name = "loam"

    def __init__(self, options: LoamOptions | None = None, runtime: Runtime | None = None):
        super().__init__(options or LoamOptions(), runtime)
        # the feature settings that are options (the rest keep LOAM's values)
        names = [f.name for f in fields(FeatureSettings) if f.name in LoamOptions.model_fields]
        self._settings = FeatureSettings(**{name: getattr(self.options, name) for name in names})
        self.reset()

    def settings(self) -> dict:
        return {"library": "selfvoxelo (NumPy, SciPy)", "after": "Zhang and Singh, RSS 2014; A-LOAM"}

    def reset(self) -> None:
        self._previous: tuple[Target, Target] | None = None
        self.features: Features | None = None  # the last sweep's

    def _features(self, points: np.ndarray, timer: StageTimer) -> Features:
        o = self.options
        with timer.stage("features"):
            features = extract_features(points, self._settings)
        if len(features.edges) < o.min_edges or len(features.planes) < o.min_planes:
            raise SweepUnusable(
                f"only {len(features.edges)} edge and {len(features.planes)} planar points "
                f"(need {o.min_edges} and {o.min_planes})"
            )
        return features

    def register(
        self,
        points: np.ndarray,
        timer: StageTimer,
        prior: np.ndarray | None = None,
        interval_s: float = NOMINAL_INTERVAL_S,
    ) -> np.ndarray | None:
        o = self.options
        features = self._features(points, timer)
        targets = self._previous
        self._previous = (
            Target(features.less_sharp, features.less_sharp_rings),
            Target(features.less_flat, features.less_flat_rings),
        )
        self.features = features
        if targets is None:
            return None
        pose = initial_guess(o.init, prior)
        with timer.stage("registration"):
            for _ in range(o.rounds):
                matches = ring_correspondences(features.edges, features.planes, pose, *targets)
                if len(matches) < o.min_matches:
                    raise RegistrationFailed(f"loam: only {len(matches)} features matched the previous sweep's")
                pose = solve(pose, matches, o.iterations, o.huber_m)
        if not np.all(np.isfinite(pose)):
            raise RegistrationFailed("loam: the solver diverged")
        return pose


@register_method("loam+mapping", LoamMappingOptions, "LOAM's odometry refined against its feature map")
class LoamWithMapping(OdometryMethod):
    name = "loam+mapping"

    def __init__(self, options: LoamMappingOptions | None = None, runtime: Runtime | None = None):
        options = options or LoamMappingOptions()
        super().__init__(options, runtime)
        odometry = {key: getattr(options, key) for key in LoamOptions.model_fields}
        self.odometry = LoamOdometry(LoamOptions(**odometry), self.runtime)
        self.reset()

    def settings(self) -> dict:
        return {**self.odometry.settings(), "mapping": "LOAM's scan-to-map stage, every sweep"}

    def reset(self) -> None:
        self.odometry.reset()
        self.untrusted = 0  # sweeps whose map registration found too few matches
        self.pose = np.eye(4)  # the last sweep's refined pose in the map frame
        self._origin = np.eye(4)  # the refined pose of the sweep before it
        self._edge_map = np.zeros((0, 3))
        self._plane_map = np.zeros((0, 3))
        self._maps: tuple[Target, Target] | None = None
        self._odometry_motion = np.eye(4)  # the odometry's last motion, its next start
        self._odometry_interval = NOMINAL_INTERVAL_S

    def counts(self) -> dict[str, int]:
        return {"untrusted": self.untrusted}

    def register(
        self,
        points: np.ndarray,
        timer: StageTimer,
        prior: np.ndarray | None = None,
        interval_s: float = NOMINAL_INTERVAL_S,
    ) -> np.ndarray | None:
        o = self.options
        self._origin = self.pose
        # LOAM's odometry keeps its own chain, started from its own last motion, as in A-LOAM: the
        # map's corrections do not reach it (fed back, they made the two drift together).
        start = constant_velocity(self._odometry_motion, interval_s / self._odometry_interval)
        delta = self.odometry.register(points, timer, start, interval_s)
        if delta is not None:
            self._odometry_motion, self._odometry_interval = delta, interval_s
        edges, planes = self._map_resolution(self.odometry.features)
        if delta is None:
            with timer.stage("mapping"):
                self._add_to_map(edges, planes, self.pose)
            return None
        guess = self.pose @ delta
        pose = guess
        with timer.stage("mapping"):
            for _ in range(o.map_rounds):
                matches = map_correspondences(edges, planes, pose, *self._maps)
                if len(matches) < o.min_matches:
                    break
                pose = solve(pose, matches, o.map_iterations, o.huber_m)
        if len(matches) < o.min_matches or not np.all(np.isfinite(pose)):
            log.warning("%s: only %d features matched the map; keeping the odometry's motion", self.name, len(matches))
            self.untrusted += 1
            pose = guess
        self.pose = pose
        with timer.stage("mapping"):
            self._add_to_map(edges, planes, pose)
        return inverse_pose(self._origin) @ pose

    def _map_resolution(self, features: Features) -> tuple[np.ndarray, np.ndarray]:
        """A sweep's edges and planar points as the map holds them (A-LOAM's voxels)."""
        o = self.options
        return downsample(features.less_sharp, o.map_edge_voxel_m), downsample(features.less_flat, o.map_plane_voxel_m)

    def _add_to_map(self, edges: np.ndarray, planes: np.ndarray, pose: np.ndarray) -> None:
        o, centre = self.options, pose[:3, 3]

        def grown(old: np.ndarray, new: np.ndarray, voxel_m: float) -> np.ndarray:
            cloud = np.concatenate([old, new @ pose[:3, :3].T + centre])
            return downsample(cloud[np.linalg.norm(cloud - centre, axis=1) <= o.map_radius_m], voxel_m)

        self._edge_map = grown(self._edge_map, edges, o.map_edge_voxel_m)
        self._plane_map = grown(self._plane_map, planes, o.map_plane_voxel_m)
        self._maps = (Target(self._edge_map), Target(self._plane_map))

    def correct(self, motion: np.ndarray) -> None:
        # The pipeline replaced this frame's motion: the odometry goes on from it, and the map
        # restarts from this sweep at that pose.
        self.pose = self._origin @ motion
        self._odometry_motion = motion
        self._edge_map = np.zeros((0, 3))
        self._plane_map = np.zeros((0, 3))
        if self.odometry.features is not None:
            self._add_to_map(*self._map_resolution(self.odometry.features), self.pose)
