"""Methods `net+mapping` (the paper's "w/ mapping"): the network's motion refined by scan-to-map
registration against a local map of recent sweeps; and `cv+mapping`, the same back end started
from the last motion (constant velocity) instead, which shows what the network adds to it.

Each frame a guess method (the network, or constant velocity) predicts the motion from the
previous sweep. The current sweep (downsampled, with covariances) is then registered by VGICP
(small_gicp) to a Gaussian voxel map of the last keyframes, starting from the previous refined
pose times that guess (`_align` also starts from the last motion where the guess is far from it,
and retries a doubtful fit from a coarse map). A sweep becomes a keyframe once the car has moved
`keyframe_m` or turned `keyframe_deg`; voxels no keyframe touched for `window_keyframes`
keyframes are dropped. A registration with too few inliers, or one further from both the guess and
the last trusted motion than `max_disagreement_mps` / `_dps` allow, is not trusted: the frame
keeps the guess (logged) and the map restarts from this sweep there, so that map and trajectory
agree again. Why each safeguard is there, with its measurements: docs/findings.md.

Where the fits from the guess and from the last motion end about as far apart as they started,
with about as many inliers, the map did not choose (along a road with nothing beside it a fit
keeps its start, and the inliers favour the sweep the map was built from): `ties: speed-filter`
keeps the fit nearer to a filter of the network's readings of the speed (`StepFilter`), and
refuses a coarse retry out of it. The last motion alone would never pick up a change of speed.

`net+mapping` with `network: when-needed` starts from the last motion, as `cv+mapping` does, and
has the network read the pair only where that start is in doubt: no trusted last motion, or a fit
from it that is doubtful or far from its start. A frame then costs the back end's time but where
the network is read (both sweeps encoded).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import small_gicp
from pydantic import Field, create_model

from ..errors import log
from ..geometry import inverse_pose, nearest_rotation, rotation_angle, translation_norm
from .constant_velocity import ConstantVelocity
from .guard import MotionGuard
from .method import (
    NOMINAL_INTERVAL_S,
    DeskewOptions,
    MethodOptions,
    OdometryMethod,
    Runtime,
    SweepUnusable,
    register_method,
)
from .network import NetOptions, NetworkOdometry, inference_overrides
from .step_filter import StepFilter
from .timing import StageTimer

# A downsampled sweep with fewer points is unusable: no registration of it could be trusted.
MIN_CLOUD_POINTS = 100


class ScanToMapOptions(DeskewOptions):
    downsampling_m: float = Field(0.25, gt=0.0, description="voxel grid each sweep is downsampled on")
    neighbors: int = Field(10, ge=3, description="points each covariance is estimated from")
    map_voxel_m: float = Field(
        0.5, gt=0.0, description="voxel of the Gaussian map (1 m voxels let a fit slide along a road)"
    )
    window_keyframes: int = Field(30, ge=1, description="keyframes a map voxel lives without being touched")
    keyframe_m: float = Field(1.0, gt=0.0, description="a sweep this far from the last keyframe becomes one")
    keyframe_deg: float = Field(5.0, gt=0.0, description="or one turned this far")
    max_correspondence_distance_m: float = Field(1.0, gt=0.0, description="farther matches are left out")
    max_iterations: int = Field(30, ge=1, description="VGICP iterations")
    coarse_voxel_m: float = Field(
        4.0, ge=0.0, description="voxel of the coarse map a doubtful fit retries from (0: none)"
    )
    coarse_iterations: int = Field(10, ge=1, description="iterations of the coarse alignment")
    retry_below_inlier_ratio: float = Field(
        0.8, ge=0.0, le=1.0, description="a fit keeping less of the sweep as inliers is retried from the coarse map"
    )
    second_start_m: float = Field(0.5, ge=0.0, description="a guess this far from the last motion: start from both")
    second_start_deg: float = Field(1.0, ge=0.0, description="or one turned this far from it")
    last_motion_margin: float = Field(
        0.02, ge=0.0, description="share of the sweep by which the last motion's fit wins a tie of inliers"
    )
    min_inliers: int = Field(200, ge=1, description="fewer inliers: the registration is not trusted")
    min_inlier_ratio: float = Field(0.3, ge=0.0, le=1.0, description="a smaller share of the sweep: not trusted")
    max_disagreement_mps: float = Field(15.0, gt=0.0, description="how far a fit may move from its start, m/s")
    max_disagreement_dps: float = Field(80.0, gt=0.0, description="how far a fit may turn from its start, deg/s")


# net+mapping's guess is one plain reading of the network, whatever the checkpoint's own reading:
# the map does the precise work.
ONE_PLAIN_PASS = {"refine_passes": 1, "mirror_average": False, "reverse_average": False}

NetWithMappingOptions = create_model(
    "NetWithMappingOptions",
    __base__=ScanToMapOptions,
    __doc__="The back end's options, the checkpoint, and the network's reading that starts each registration.",
    network=(
        Literal["every-frame", "when-needed"],
        Field(
            "every-frame",
            description="every-frame: each registration starts from the network's motion (and from the last "
            "motion where the two are far apart); when-needed: from the last motion, and the network reads the "
            "pair only where that motion was not trusted, or its fit is doubtful or moved far from its start "
            "(it cannot free a fit stuck at the first pair of a drive that starts on the move)",
        ),
    ),
    max_acceleration_mps2=(
        float,
        Field(
            10.0,
            gt=0.0,
            description="the network's fit is not kept where it implies a harder acceleration than this from "
            "the last trusted motion and the last motion's fit does not (every-frame: where the last motion is "
            "beyond the network's reach)",
        ),
    ),
    ties=(
        Literal["last-motion", "speed-filter"],
        Field(
            "speed-filter",
            description="every-frame: which of the fits from the network and from the last motion wins where they "
            "end about as far apart as they started, with about as many inliers (the map did not choose); "
            "last-motion: the last motion's, as in any tie; speed-filter: the one nearer to a filter of the "
            "network's readings of the speed, which also refuses a coarse retry out of it (along a bare road a fit "
            "keeps its start, and the last motion's sticks)",
        ),
    ),
    filter_acceleration_mps2=(
        float,
        Field(2.0, gt=0.0, description="speed-filter: how fast the car's velocity may change, m/s^2 (one sigma)"),
    ),
    network_step_error_m=(
        float,
        Field(0.3, gt=0.0, description="speed-filter: the network's error on a step's translation, m (one sigma)"),
    ),
    tie_inlier_margin=(
        float,
        Field(
            0.1,
            ge=0.0,
            le=1.0,
            description="speed-filter: fits whose inliers differ by more than this share of the sweep are no tie",
        ),
    ),
    tie_apart_share=(
        float,
        Field(
            0.5,
            ge=0.0,
            description="speed-filter: two fits that end further apart than this share of their starts' "
            "distance found no one place: the map did not choose between them",
        ),
    ),
    network_reach_m=(
        float,
        Field(
            3.0,
            gt=0.0,
            description="every-frame: longer steps are beyond what the network reads (it reads them short): "
            "where the last motion is longer, its fit is held to `max_acceleration_mps2`, and the speed filter "
            "decides no tie",
        ),
    ),
    network_reach_deg=(
        float,
        Field(5.0, gt=0.0, description="every-frame: nor does it read a turn sharper than this, deg a step"),
    ),
    checkpoint=(NetOptions.model_fields["checkpoint"].annotation, NetOptions.model_fields["checkpoint"]),
    **inference_overrides(ONE_PLAIN_PASS),
)


class ScanToMap(OdometryMethod):
    """The scan-to-map back end around a guess method, whose motion starts each registration."""

    @property
    def uses_device(self) -> bool:
        return self.guess.uses_device

    def __init__(self, guess: OdometryMethod, options: ScanToMapOptions, runtime: Runtime):
        super().__init__(options, runtime)
        self.guess = guess
        # how far a registration may move from the motion it started from: the pipeline's guard, narrower
        self.bounds = MotionGuard(
            max_speed_mps=options.max_disagreement_mps, max_turn_rate_dps=options.max_disagreement_dps
        )
        self.reset()

    def settings(self) -> dict:
        return {
            "initial_guess": {"method": self.guess.name, **self.guess.settings()},
            "registration": "VGICP scan-to-map (small_gicp GaussianVoxelMap)",
        }

    def reset(self) -> None:
        self.guess.reset()
        self.untrusted = 0
        self.trusted_by_last_motion = 0  # registrations trusted on the last motion's word, not the guess's
        self.retried = 0  # registrations tried again from the coarse map's alignment
        self.retries_kept = 0
        self.also_from_last_motion = 0  # registrations also started from the last motion, the guess being far
        self.also_from_last_motion_kept = 0
        self._new_map()
        self.pose = np.eye(4)  # refined pose of the last sweep in the map frame
        self._origin = np.eye(4)  # refined pose of the sweep before this one
        self._last_cloud = None  # the last sweep, downsampled (None where it failed before that)
        self._last_trusted = None  # the last frame's motion where its registration was trusted

    def counts(self) -> dict[str, int]:
        names = ("untrusted", "trusted_by_last_motion", "retried", "retries_kept")
        names += ("also_from_last_motion", "also_from_last_motion_kept")
        return {name: getattr(self, name) for name in names}

    def _new_map(self) -> None:
        o = self.options
        self.local_map = small_gicp.GaussianVoxelMap(o.map_voxel_m)
        self.local_map.set_lru(horizon=o.window_keyframes, clear_cycle=1)
        self.coarse_map = None
        if o.coarse_voxel_m > 0:
            self.coarse_map = small_gicp.GaussianVoxelMap(o.coarse_voxel_m)
            self.coarse_map.set_lru(horizon=o.window_keyframes, clear_cycle=1)
        self.keyframe = None  # pose of the last keyframe

    def _cloud(self, points: np.ndarray, timer: StageTimer):
        o, threads = self.options, self.runtime.threads
        with timer.stage("mapping"):
            cloud = small_gicp.voxelgrid_sampling(points[:, :3].astype(np.float64), o.downsampling_m, threads)
            small_gicp.estimate_covariances(cloud, small_gicp.KdTree(cloud, threads), o.neighbors, threads)
        return cloud

    def _maybe_insert(self, cloud, pose: np.ndarray) -> None:
        if self.keyframe is not None:
            delta = inverse_pose(self.keyframe) @ pose
            moved = translation_norm(delta) >= self.options.keyframe_m
            turned = np.degrees(rotation_angle(delta[:3, :3])) >= self.options.keyframe_deg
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
        o = self.options
        cloud = self._cloud(points, timer)
        if cloud.size() < MIN_CLOUD_POINTS:  # before the guess's register: no state has changed yet
            raise SweepUnusable(f"only {cloud.size()} points after {o.downsampling_m} m downsampling")
        self._origin = self.pose
        self._last_cloud = None
        predicted = self.guess.register(points, timer, prior, interval_s)
        self._last_cloud = cloud
        if predicted is None and self.keyframe is None:  # the first sweep starts the map
            self.pose = np.eye(4)
            with timer.stage("mapping"):
                self._maybe_insert(cloud, self.pose)
            return None
        if predicted is None:  # the guess had no previous sweep (a network that failed on it): the prior
            predicted = prior if prior is not None else np.eye(4)
        else:
            self._guessed(predicted, interval_s)
        guess = self._rigid(self.pose @ predicted)
        starts = [guess]
        if prior is not None:  # a guess that is the last motion (cv+mapping) is never far from it
            last = self._rigid(self.pose @ prior)
            if self._far_apart(guess, last):
                starts.append(last)
        with timer.stage("mapping"):
            result = self._align(cloud, starts, interval_s)
        result, guess = self._second_opinion(cloud, points, result, guess, interval_s, timer)
        refined = np.asarray(result.T_target_source)
        step, turn = self._disagreement(guess, refined)
        inliers = result.num_inliers / max(cloud.size(), 1)
        converged = (
            result.num_inliers >= o.min_inliers and inliers >= o.min_inlier_ratio and bool(np.all(np.isfinite(refined)))
        )
        agrees = self._agrees(guess, refined, interval_s)
        if converged and not agrees and self._last_trusted is not None:
            agrees = self._agrees(self.pose @ self._last_trusted, refined, interval_s)
            self.trusted_by_last_motion += int(agrees)
        if not (converged and agrees):
            log.warning(
                "%s: registration not trusted (%d inliers, %.0f%% of the sweep; %.2f m / %.2f deg from "
                "its start); keeping the motion it started from",
                self.name,
                result.num_inliers,
                100 * inliers,
                step,
                turn,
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
        # on this frame's pose, so a guess that repeats the last motion would grow it every frame.
        pose = pose.copy()
        pose[:3, :3] = nearest_rotation(pose[:3, :3])
        return pose

    def _align(self, cloud, starts: list[np.ndarray], interval_s: float):
        """VGICP to the local map from the guess and, where the guess is far from the last motion,
        from the last motion too: the fit with more inliers is kept, ties within
        `last_motion_margin` of the sweep going to the last motion (a guess that reads a step short
        converges near itself along a highway's barriers). A best fit that did not converge or kept
        few inliers (a start beyond the map voxels' reach) is tried again from an alignment to the
        coarse map, whose wider voxels reach further, and kept if it has more inliers."""
        o, size = self.options, max(cloud.size(), 1)

        def fine(start):
            return small_gicp.align(
                self.local_map,
                cloud,
                start,
                max_correspondence_distance=o.max_correspondence_distance_m,
                num_threads=self.runtime.threads,
                max_iterations=o.max_iterations,
            )

        best, best_start = fine(starts[0]), starts[0]
        for start in starts[1:]:
            self.also_from_last_motion += 1
            other = fine(start)
            if self._last_motion_wins(best, best_start, other, start, size, interval_s):
                self.also_from_last_motion_kept += 1
                best, best_start = other, start
        if self.coarse_map is None or not self._doubtful(best, size):
            return best
        self.retried += 1
        coarse = small_gicp.align(
            self.coarse_map,
            cloud,
            best_start,
            max_correspondence_distance=o.coarse_voxel_m,
            num_threads=self.runtime.threads,
            max_iterations=o.coarse_iterations,
        )
        retry = fine(np.asarray(coarse.T_target_source))
        if self._retry_wins(best, retry, interval_s):
            self.retries_kept += 1
            return retry
        return best

    def _guessed(self, motion: np.ndarray, interval_s: float) -> None:
        """Sees the guess's motion before any fit starts from it: the back end alone needs nothing."""

    def _last_motion_wins(
        self, guess_fit, guess_start: np.ndarray, last_fit, last_start: np.ndarray, size: int, interval_s: float
    ) -> bool:
        """Of the fits from the guess and from the last motion: more inliers wins, and a tie within
        `last_motion_margin` of the sweep goes to the last motion."""
        return last_fit.num_inliers + self.options.last_motion_margin * size > guess_fit.num_inliers

    def _retry_wins(self, fit, retry, interval_s: float) -> bool:
        """The retry from the coarse map replaces a doubtful fit where it keeps more inliers."""
        return retry.num_inliers > fit.num_inliers

    def _second_opinion(
        self, cloud, points: np.ndarray, result, start: np.ndarray, interval_s: float, timer: StageTimer
    ):
        """(fit, the start it came from) once the method has tried any start beyond its guess's: the
        back end alone tries none."""
        return result, start

    def _doubtful(self, result, size: int) -> bool:
        """A fit that did not converge or kept under `retry_below_inlier_ratio` of the sweep."""
        return not result.converged or result.num_inliers < self.options.retry_below_inlier_ratio * size

    def _far_apart(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Two poses of a sweep further apart than the second-start thresholds."""
        metres, degrees = self._disagreement(a, b)
        return metres > self.options.second_start_m or degrees > self.options.second_start_deg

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


@register_method("net+mapping", NetWithMappingOptions, "the network's motion refined by scan-to-map registration")
class NetworkWithMapping(ScanToMap):
    """The back end started from the network's motion; with `network: when-needed`, from the last
    motion, the network reading the pair only where that fit is in doubt."""

    name = "net+mapping"

    def __init__(self, options: MethodOptions | None = None, runtime: Runtime | None = None, net=None):
        options = options or NetWithMappingOptions()
        runtime = runtime or Runtime()
        reading = NetOptions(**{key: getattr(options, key) for key in NetOptions.model_fields})
        self.network = NetworkOdometry(reading, runtime, net)
        super().__init__(self.network if options.network == "every-frame" else ConstantVelocity(), options, runtime)

    @property
    def every_frame(self) -> bool:
        return self.options.network == "every-frame"

    @property
    def uses_device(self) -> bool:
        return self.network.uses_device

    def settings(self) -> dict:
        settings = super().settings()
        if not self.every_frame:
            settings["network"] = {"method": self.network.name, **self.network.settings(), "runs": "when needed"}
        return settings

    def resolved_options(self) -> dict:
        return {**self.options.model_dump(mode="json"), **self.network.resolved_options()}

    def reset(self) -> None:
        super().reset()
        self.network.reset()
        self.network_read = 0  # frames whose pair the network read (when-needed)
        self.network_kept = 0  # and whose fit from the network's motion was kept
        self.ties_to_filter = 0  # ties of two fits the speed filter decided
        self.ties_to_filter_network = 0  # and gave to the network's fit
        self._previous_points = None  # the last usable sweep, which the network reads a pair from
        self.speed = StepFilter(self.options.filter_acceleration_mps2)

    @property
    def filters_speed(self) -> bool:
        return self.every_frame and self.options.ties == "speed-filter"

    def counts(self) -> dict[str, int]:
        counts = super().counts()
        if not self.every_frame:
            counts.update(network_read=self.network_read, network_kept=self.network_kept)
        if self.filters_speed:
            counts.update(ties_to_filter=self.ties_to_filter, ties_to_filter_network=self.ties_to_filter_network)
        return counts

    def register(
        self,
        points: np.ndarray,
        timer: StageTimer,
        prior: np.ndarray | None = None,
        interval_s: float = NOMINAL_INTERVAL_S,
    ) -> np.ndarray | None:
        motion = super().register(points, timer, prior, interval_s)
        self._previous_points = points
        return motion

    def _guessed(self, motion: np.ndarray, interval_s: float) -> None:
        """speed-filter: the network's reading, within its reach, is the filter's measurement."""
        if not self.filters_speed:
            return
        self.speed.predict(interval_s)
        if self._within_reach(motion):
            self.speed.measure(motion[:3, 3], interval_s, self.options.network_step_error_m)

    def _within_reach(self, motion: np.ndarray) -> bool:
        """A step the network can read: no longer than `network_reach_m`, no sharper than `_deg`."""
        o = self.options
        turn = np.degrees(rotation_angle(motion[:3, :3]))
        return translation_norm(motion) <= o.network_reach_m and turn <= o.network_reach_deg

    def _last_motion_wins(
        self, guess_fit, guess_start: np.ndarray, last_fit, last_start: np.ndarray, size: int, interval_s: float
    ) -> bool:
        """Every frame, where the last motion is beyond the network's reach: the network's fit
        loses where it needs a harder acceleration than the last motion's (`_implausible`).
        Within it, with the speed filter: where the two fits end about as far apart as they
        started, with about as many inliers, the map did not choose between them (its inliers
        favour the sweep it was built from there), and the fit nearer to the filter's step wins."""
        o = self.options
        plain = super()._last_motion_wins(guess_fit, guess_start, last_fit, last_start, size, interval_s)
        if not self.every_frame:
            return plain
        last_motion = inverse_pose(self.pose) @ last_start
        if not self._within_reach(last_motion):  # the network reads such a step short
            return plain or (
                self._implausible(guess_fit, last_start, interval_s)
                and not self._implausible(last_fit, last_start, interval_s)
            )
        expected = self.speed.step(interval_s)
        if not self.filters_speed or expected is None:
            return plain
        if abs(last_fit.num_inliers - guess_fit.num_inliers) > o.tie_inlier_margin * size:
            return plain
        starts = [self._step(guess_start), last_motion[:3, 3]]
        ends = [self._step(np.asarray(fit.T_target_source)) for fit in (guess_fit, last_fit)]
        apart = np.linalg.norm(starts[1] - starts[0])
        if apart <= o.second_start_m:
            return plain
        if np.linalg.norm(ends[1] - ends[0]) < o.tie_apart_share * apart:
            return plain  # the fits found one place: the map has a say
        if np.linalg.norm(expected) > o.network_reach_m:
            return plain
        self.ties_to_filter += 1
        network_nearer = np.linalg.norm(ends[0] - expected) < np.linalg.norm(ends[1] - expected)
        self.ties_to_filter_network += int(network_nearer)
        return not network_nearer

    def _retry_wins(self, fit, retry, interval_s: float) -> bool:
        """speed-filter: nor where it takes a step the network reads as out of the filter's gate
        from a fit that was inside it: the coarse map's wide voxels favour the sweep it was built
        from too."""
        wins = super()._retry_wins(fit, retry, interval_s)
        if not wins or not self.filters_speed:
            return wins
        return self._plausible(retry, interval_s) or not self._plausible(fit, interval_s)

    def _plausible(self, fit, interval_s: float) -> bool:
        """A fit whose step is within the speed filter's gate (any fit while the filter is empty)."""
        return self.speed.admits(
            self._step(np.asarray(fit.T_target_source)), interval_s, self.options.network_step_error_m
        )

    def _step(self, pose: np.ndarray) -> np.ndarray:
        """The translation from the previous sweep to this pose of the sweep, in that sweep's frame."""
        return (inverse_pose(self.pose) @ pose)[:3, 3]

    def _second_opinion(
        self, cloud, points: np.ndarray, result, start: np.ndarray, interval_s: float, timer: StageTimer
    ):
        """When needed (no trusted last motion to start from, or a fit from it that is doubtful or
        far from its start): a fit from the network's motion too, kept where it has more inliers
        by the last motion's margin and is physically plausible (`_implausible`)."""
        size = max(cloud.size(), 1)
        if self.every_frame or self._previous_points is None:
            return result, start
        moved_far = self._far_apart(start, np.asarray(result.T_target_source))
        if self._last_trusted is not None and not (self._doubtful(result, size) or moved_far):
            return result, start  # the last motion, a trusted one, was a good start
        try:
            motion, _, _ = self.network.pair_motion(self._previous_points, points, timer)
        except SweepUnusable:
            return result, start
        self.network_read += 1
        network_start = self._rigid(self.pose @ motion)
        with timer.stage("mapping"):
            other = self._align(cloud, [network_start], interval_s)
        more_inliers = other.num_inliers > result.num_inliers + self.options.last_motion_margin * size
        plausible = not self._implausible(other, start, interval_s) or self._implausible(result, start, interval_s)
        if more_inliers and plausible:
            self.network_kept += 1
            return other, network_start
        return result, start

    def _implausible(self, result, start: np.ndarray, interval_s: float) -> bool:
        """A fit further from the last trusted motion's start than `max_acceleration_mps2` allows
        in `interval_s`: along a self-similar road a wrong step can keep as many inliers as the
        right one, but no car changes speed by metres a step."""
        if self._last_trusted is None:
            return False
        metres, _ = self._disagreement(start, np.asarray(result.T_target_source))
        return metres > self.options.max_acceleration_mps2 * interval_s**2


@register_method("cv+mapping", ScanToMapOptions, "the same back end started from the last motion")
class ConstantVelocityWithMapping(ScanToMap):
    """The back end alone: each registration starts from the last refined motion, as KISS-ICP's does."""

    name = "cv+mapping"

    def __init__(self, options: ScanToMapOptions | None = None, runtime: Runtime | None = None):
        super().__init__(ConstantVelocity(), options or ScanToMapOptions(), runtime or Runtime())
