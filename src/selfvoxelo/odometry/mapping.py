"""Methods `net+mapping` (the paper's "w/ mapping"): the network's motion refined by scan-to-map
registration against a local map of recent sweeps; and `cv+mapping`, the same back end seeded by
constant velocity (the last refined motion) instead, which shows what the network adds to it.

Each frame the seed (the network, or constant velocity) predicts the motion from the previous
sweep; the current sweep (downsampled, with covariances) is then registered by VGICP (small_gicp)
to a Gaussian voxel map of the last keyframes, starting from the previous refined pose times that
prediction; where that prediction is far from the last motion (constant velocity), it is also
started from there, and a fit that did not converge or kept few inliers is tried again from an
alignment to a coarse map (4 m voxels) of the same keyframes (`_align`: both matter at lower rates,
where steps are metres long). The refined pose is the next prediction's origin. A sweep becomes a
keyframe once the car has moved `keyframe_m` or turned `keyframe_deg` since the last one; voxels no
keyframe has touched for `window` keyframes are dropped (small_gicp's LRU). A registration with too
few inliers (a count, and a share of the sweep), or one that moved further from both the prediction
and the last trusted frame's motion (constant velocity) than `max_disagreement_mps` / `_dps` allow
over the time between the sweeps, is not trusted: the frame keeps the seed's motion (logged) so one
bad alignment cannot corrupt the trajectory, and the local map restarts from this sweep at that
pose, so that the map and the trajectory agree again (registering to the old map would pull every
later frame back by the same offset, and be refused each time). The map restarts the same way when
the pipeline refuses a frame's motion (`correct`), and where the seed has no motion (a network that
could not encode the sweep before), the registration is seeded by the pipeline's prior (the last
motion).

The map does the precise work, so the network seeds it with one plain reading (`SEED_READING`:
one pass, not mirrored nor backwards, whatever the checkpoint's odometry makes): on held-out
simulated towns that scored as the full reading did at less than half the time a frame (README,
"Odometry on held-out simulated towns").

The bounds are wide (15 m/s, 80 deg/s: 1.5 m and 8 deg at 10 Hz) on purpose: the network is the
weaker of the two, off by a few tenths of a metre and up to several degrees on unseen streets, and
a converged registration with most of the sweep as inliers is then right. Measured on 300
held-out simulated urban frames: with bounds of 0.5 m / 3 deg, 52 correct registrations were
refused and the end point was 145 m off; with these, none were and it was 8 cm off. Where the network is off by more than the bounds
(a highway at twice the speeds it was trained on), the last motion vouches for a registration that
agrees with it: two of the three estimates agree. The bounds are rates, so that a sequence at a
lower rate gets the wider bounds its larger motions need: held to 1.5 m and 8 deg at 3.3 Hz, a
constant-velocity seed had 55 right registrations in turns refused (README).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import small_gicp

from ..errors import log
from ..geometry import inverse_pose, nearest_rotation, rotation_angle, translation_norm
from .constant_velocity import ConstantVelocity
from .guard import MotionGuard
from .method import NOMINAL_INTERVAL_S, OdometryMethod, register_method
from .network import NetworkOdometry
from .timing import StageTimer

# The inference keys of the network's reading that seeds the map. The own yaw is left at 0: it is
# measured on a checkpoint's own reading, and the map takes out what a seed is off by.
SEED_READING = {"refine_passes": 1, "mirror_average": False, "reverse_average": False, "own_yaw_bias_deg": 0.0}


class ScanToMap(OdometryMethod):
    """The scan-to-map back end around a seed method, whose motion starts each registration.

    Each sweep's covariances come from its 10 nearest points (small_gicp's own default): with 20,
    which span about a metre at 0.25 m downsampling and round off edges and corners, cv+mapping
    scored 0.130 / 0.192 % on training towns 03 / 04 (urban / highway) against 0.071 / 0.143 with
    10, and 14-26 ms a frame slower. Coarser downsampling (0.4-0.5 m) was as accurate there and
    about twice as fast, but put a real KITTI 07 frame 12 mm off where 0.25 m keeps every frame
    within 1 cm (README, "Odometry on held-out simulated towns")."""

    def __init__(
        self,
        seed: OdometryMethod,
        threads: int = 2,
        downsampling: float = 0.25,
        neighbors: int = 10,
        map_voxel: float = 1.0,
        window: int = 30,
        keyframe_m: float = 1.0,
        keyframe_deg: float = 5.0,
        max_correspondence_distance: float = 1.0,
        max_iterations: int = 30,
        coarse_voxel: float = 4.0,
        coarse_iterations: int = 10,
        retry_inlier_ratio: float = 0.8,
        second_start_m: float = 0.5,
        second_start_deg: float = 1.0,
        last_motion_margin: float = 0.02,
        min_inliers: int = 200,
        min_inlier_ratio: float = 0.3,
        max_disagreement_mps: float = 15.0,
        max_disagreement_dps: float = 80.0,
        **_ignored,
    ):
        self.seed = seed
        self.threads = threads
        self.downsampling = downsampling
        self.neighbors = neighbors
        self.map_voxel = map_voxel
        self.window = window
        self.keyframe_m = keyframe_m
        self.keyframe_deg = keyframe_deg
        self.max_correspondence_distance = max_correspondence_distance
        self.max_iterations = max_iterations
        self.coarse_voxel = coarse_voxel
        self.coarse_iterations = coarse_iterations
        self.retry_inlier_ratio = retry_inlier_ratio
        self.second_start_m = second_start_m
        self.second_start_deg = second_start_deg
        self.last_motion_margin = last_motion_margin
        self.min_inliers = min_inliers
        self.min_inlier_ratio = min_inlier_ratio
        # how far a registration may move from the motion it started from: the pipeline's guard, with narrower rates
        self.bounds = MotionGuard(max_speed_mps=max_disagreement_mps, max_turn_rate_dps=max_disagreement_dps)
        self.reset()

    def settings(self) -> dict:
        return {
            "seed": {"method": self.seed.name, **self.seed.settings()},
            "registration": "VGICP scan-to-map (small_gicp GaussianVoxelMap)",
            "downsampling_m": self.downsampling,
            "neighbors": self.neighbors,
            "map_voxel_m": self.map_voxel,
            "window_keyframes": self.window,
            "keyframe_m": self.keyframe_m,
            "keyframe_deg": self.keyframe_deg,
            "max_correspondence_distance_m": self.max_correspondence_distance,
            "max_iterations": self.max_iterations,
            "coarse_voxel_m": self.coarse_voxel,
            "coarse_iterations": self.coarse_iterations,
            "retry_below_inlier_ratio": self.retry_inlier_ratio,
            "second_start_beyond": {"m": self.second_start_m, "deg": self.second_start_deg},
            "last_motion_margin": self.last_motion_margin,
            "min_inliers": self.min_inliers,
            "min_inlier_ratio": self.min_inlier_ratio,
            "max_disagreement_mps": self.bounds.max_speed_mps,
            "max_disagreement_dps": self.bounds.max_turn_rate_dps,
            "trusted_within_bounds_of": "the prediction or the last trusted motion",
            "threads": self.threads,
        }

    def reset(self) -> None:
        self.seed.reset()
        self.untrusted = 0
        self.vouched = 0  # registrations trusted on the last motion's word, not the seed's
        self.retried = 0  # registrations tried again from the coarse map's alignment
        self.retries_kept = 0
        self.second_starts = 0  # registrations also started from the last motion, the seed's being far from it
        self.second_starts_kept = 0
        self._new_map()
        self.pose = np.eye(4)  # refined pose of the last sweep in the map frame
        self._origin = np.eye(4)  # refined pose of the sweep before this one
        self._last_cloud = None  # the last sweep, downsampled (None where it failed before that)
        self._last_trusted = None  # the last frame's motion where its registration was trusted

    def counts(self) -> dict[str, int]:
        return {
            "untrusted": self.untrusted,
            "vouched": self.vouched,
            "retried": self.retried,
            "retries_kept": self.retries_kept,
            "second_starts": self.second_starts,
            "second_starts_kept": self.second_starts_kept,
        }

    def _new_map(self) -> None:
        self.local_map = small_gicp.GaussianVoxelMap(self.map_voxel)
        self.local_map.set_lru(horizon=self.window, clear_cycle=1)
        self.coarse_map = None
        if self.coarse_voxel > 0:
            self.coarse_map = small_gicp.GaussianVoxelMap(self.coarse_voxel)
            self.coarse_map.set_lru(horizon=self.window, clear_cycle=1)
        self.keyframe = None  # pose of the last keyframe

    def _cloud(self, points: np.ndarray, timer: StageTimer):
        with timer.stage("mapping"):
            cloud = small_gicp.voxelgrid_sampling(points[:, :3].astype(np.float64), self.downsampling, self.threads)
            small_gicp.estimate_covariances(cloud, small_gicp.KdTree(cloud, self.threads), self.neighbors, self.threads)
        return cloud

    def _maybe_insert(self, cloud, pose: np.ndarray) -> None:
        if self.keyframe is not None:
            delta = inverse_pose(self.keyframe) @ pose
            moved = translation_norm(delta) >= self.keyframe_m
            turned = np.degrees(rotation_angle(delta[:3, :3])) >= self.keyframe_deg
            if not (moved or turned):
                return
        self.local_map.insert(cloud, pose)
        if self.coarse_map is not None:
            self.coarse_map.insert(cloud, pose)
        self.keyframe = pose.copy()

    def register(
        self,
        points: np.ndarray,
        timer: StageTimer,
        prior: np.ndarray | None = None,
        interval_s: float = NOMINAL_INTERVAL_S,
    ) -> np.ndarray | None:
        self._origin = self.pose
        self._last_cloud = None
        predicted = self.seed.register(points, timer, prior, interval_s)
        cloud = self._last_cloud = self._cloud(points, timer)
        if predicted is None and self.keyframe is None:  # the first sweep starts the map
            self.pose = np.eye(4)
            with timer.stage("mapping"):
                self._maybe_insert(cloud, self.pose)
            return None
        if predicted is None:  # the seed had no previous sweep (a network that failed on it): seed from the prior
            predicted = prior if prior is not None else np.eye(4)
        guess = self._rigid(self.pose @ predicted)
        starts = [guess]
        if prior is not None:  # a seed that is the last motion (cv+mapping) is never far from it
            last = self._rigid(self.pose @ prior)
            far_m, far_deg = self._disagreement(guess, last)
            if far_m > self.second_start_m or far_deg > self.second_start_deg:
                starts.append(last)
        with timer.stage("mapping"):
            result = self._align(cloud, starts)
        refined = np.asarray(result.T_target_source)
        step, turn = self._disagreement(guess, refined)
        inliers = result.num_inliers / max(cloud.size(), 1)
        converged = (
            result.num_inliers >= self.min_inliers
            and inliers >= self.min_inlier_ratio
            and bool(np.all(np.isfinite(refined)))
        )
        agrees = self._agrees(guess, refined, interval_s)
        if converged and not agrees and self._last_trusted is not None:
            agrees = self._agrees(self.pose @ self._last_trusted, refined, interval_s)
            self.vouched += int(agrees)
        if not (converged and agrees):
            log.warning(
                "%s: registration not trusted (%d inliers, %.0f%% of the sweep; %.2f m / %.2f deg from "
                "the prediction); keeping the seed's motion (%s)",
                self.name,
                result.num_inliers,
                100 * inliers,
                step,
                turn,
                self.seed.name,
            )
            self.untrusted += 1
            refined = guess
            self._new_map()
        motion = inverse_pose(self.pose) @ refined
        self._last_trusted = motion if converged and agrees else None
        self.pose = refined
        with timer.stage("mapping"):
            self._maybe_insert(cloud, refined)
        return motion

    @staticmethod
    def _rigid(pose: np.ndarray) -> np.ndarray:
        # small_gicp keeps whatever non-rigid part its initial guess has, and the next guess is built
        # on this frame's pose, so a seed that repeats the last motion (cv+mapping) grows it threefold
        # a frame (measured: the rotation's determinant at 0.63 forty frames in); so it starts rigid.
        pose = pose.copy()
        pose[:3, :3] = nearest_rotation(pose[:3, :3])
        return pose

    def _align(self, cloud, starts: list[np.ndarray]):
        """VGICP to the local map from the seed's guess and, where the seed is far from the last
        motion, from the last motion too; the fit with more inliers is kept, ties within
        `last_motion_margin` of the sweep's points going to the last motion. Why both: a seed that
        reads a highway's steps at 3.3 Hz metres short (the network, trained on 10 Hz town steps)
        converges near itself along the road's barriers, with most of the sweep as inliers, and is
        trusted: net+mapping on held-out highway 01 at 3.3 Hz scored 96.12 % against cv+mapping's
        0.23, and with plain "more inliers" 17.16 %, where a stretch with nothing to fix the
        motion along the road let the seed's fit win by chance (README).
        A best fit that did not converge or kept few inliers (a guess too far off for the map's
        1 m voxels: constant velocity at the start of a turn at a low rate, metres off at range)
        is tried again from an alignment to the coarse map, whose wider voxels reach further, and
        kept if it has more inliers. On held-out urban 00 at 3.3 Hz, where three frames were 5-9
        deg off, t_rel 2.40 -> 0.06 % (README). Only those frames pay for it: aligning to the
        coarse map first every frame drifted along the highway's barriers and slowed the fine pass."""
        size = max(cloud.size(), 1)

        def fine(start):
            return small_gicp.align(
                self.local_map,
                cloud,
                start,
                max_correspondence_distance=self.max_correspondence_distance,
                num_threads=self.threads,
                max_iterations=self.max_iterations,
            )

        best, best_start = fine(starts[0]), starts[0]
        for start in starts[1:]:
            self.second_starts += 1
            other = fine(start)
            if other.num_inliers + self.last_motion_margin * size > best.num_inliers:
                self.second_starts_kept += 1
                best, best_start = other, start
        doubtful = not best.converged or best.num_inliers < self.retry_inlier_ratio * size
        if self.coarse_map is None or not doubtful:
            return best
        self.retried += 1
        coarse = small_gicp.align(
            self.coarse_map,
            cloud,
            best_start,
            max_correspondence_distance=self.coarse_voxel,
            num_threads=self.threads,
            max_iterations=self.coarse_iterations,
        )
        retry = fine(np.asarray(coarse.T_target_source))
        if retry.num_inliers > best.num_inliers:
            self.retries_kept += 1
            return retry
        return best

    def _agrees(self, guess: np.ndarray, refined: np.ndarray, interval_s: float) -> bool:
        return self.bounds.check(inverse_pose(guess) @ refined, interval_s) is None

    @staticmethod
    def _disagreement(guess: np.ndarray, refined: np.ndarray) -> tuple[float, float]:
        """(metres, degrees) between two poses of the same sweep."""
        delta = inverse_pose(guess) @ refined
        return float(translation_norm(delta)), float(np.degrees(rotation_angle(delta[:3, :3])))

    def correct(self, motion: np.ndarray) -> None:
        # The pipeline replaced this frame's motion: re-anchor on it. If register got as far as this
        # sweep's cloud, it may have put it in the map at the refused pose: restart the map from it.
        self.pose = self._origin @ motion
        self._last_trusted = None
        if self._last_cloud is not None:
            self._new_map()
            self._maybe_insert(self._last_cloud, self.pose)


@register_method("net+mapping")
class NetworkWithMapping(ScanToMap):
    name = "net+mapping"

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        device: str = "cpu",
        model=None,
        seed_reading: dict | None = None,
        **options,
    ):
        from ..model.network import reading_with

        network = NetworkOdometry(checkpoint=checkpoint, device=device, model=model)
        # {} seeds with the checkpoint's own reading
        self.seed_reading = SEED_READING if seed_reading is None else seed_reading
        network.model = reading_with(network.model, **self.seed_reading)
        super().__init__(network, **options)

    def settings(self) -> dict:
        return {**super().settings(), "seed_reading": self.seed_reading}


@register_method("cv+mapping")
class ConstantVelocityWithMapping(ScanToMap):
    """The back end alone: each registration starts from the last refined motion, as KISS-ICP's does."""

    name = "cv+mapping"

    def __init__(self, **options):
        super().__init__(ConstantVelocity(), **options)
