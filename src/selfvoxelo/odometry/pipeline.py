"""The odometry pipeline: feed a sequence's sweeps to a method, accumulate its motions into a
trajectory, time every stage, and fall back to constant velocity on a degenerate frame.

Raw sweeps (a sequence's `raw_sweeps`) are deskewed before a method that wants it sees them, with
the constant-velocity guess of this frame (the last motion); a method that `deskews_itself`
(KISS-ICP) gets the points' times instead.

An unusable sweep (too few points) never reaches the method's state: the frame falls back, and the
next sweep is registered against the last usable one, its motion then reduced by the fallback's."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from ..datasets import LidarSequence
from ..errors import ConfigError, log
from ..geometry import inverse_pose
from ..threads import ThreadPolicy
from .constant_velocity import constant_velocity
from .deskew import azimuth_times, deskew
from .guard import MotionGuard
from .method import NOMINAL_INTERVAL_S, OdometryMethod, RegistrationFailed, SweepUnusable
from .timing import StageTimer

# A sweep with fewer points is a sensor fault for every method (a KITTI sweep has about 120k).
MIN_SWEEP_POINTS = 100


@dataclass
class OdometryResult:
    sequence: LidarSequence
    method: OdometryMethod
    frames: range
    poses: np.ndarray  # [N, 4, 4] LiDAR frame, first pose the identity
    timer: StageTimer
    points_per_sweep: float
    fallbacks: list[tuple[int, str]] = field(default_factory=list)

    @property
    def ground_truth(self) -> np.ndarray | None:
        """Ground truth of the frames run, re-based to start at the identity as the estimate does."""
        if self.sequence.poses is None:
            return None
        gt = self.sequence.poses[as_slice(self.frames)]
        return inverse_pose(gt[0]) @ gt

    @property
    def timestamps(self) -> np.ndarray:
        return np.asarray(self.sequence.timestamps)[as_slice(self.frames)]


def as_slice(frames: range) -> slice:
    return slice(frames.start, frames.stop, frames.step)


def parse_frames(text: str | None, n: int, name: str = "the sequence") -> range:
    """`A:B` or `A:B:S` (either end may be left out, negative counts from the end; every S-th
    sweep, as a sensor at 1/S of the rate would record) -> a range of >= 2 frames. An end beyond
    the sequence is refused, not cut: a run shorter than asked would pass for the one asked."""
    if not text:
        return range(0, n)
    try:
        parts = [int(v) if v.strip() else None for v in text.split(":")]
        if len(parts) not in (2, 3):
            raise ValueError
    except ValueError:
        raise ConfigError(f"--frames {text!r}: expected A:B or A:B:S, e.g. 0:200 or ::3") from None
    start, stop, step = (parts + [None])[:3]
    if step is not None and step < 1:
        raise ConfigError(f"--frames {text!r}: the step S must be a positive whole number of sweeps")
    for end in (start, stop):
        if end is not None and not -n <= end <= n:
            raise ConfigError(f"--frames {text!r}: {name} has {n} sweeps; an end must lie within -{n}..{n}")
    frames = range(n)[slice(start, stop, step)]
    if len(frames) < 2:
        raise ConfigError(f"--frames {text!r} selects {len(frames)} frame(s) of {n}; need at least 2")
    return frames


class OdometryPipeline:
    def __init__(
        self,
        sequence: LidarSequence,
        method: OdometryMethod,
        frames: range | None = None,
        guard: MotionGuard | None = None,
        progress: bool = True,
        thread_policy: ThreadPolicy | None = None,
    ):
        self.sequence = sequence
        self.thread_policy = thread_policy
        self.method = method
        self.frames = frames if frames is not None else range(len(sequence))
        self.guard = guard or MotionGuard()
        self.progress = progress

    def run(self) -> OdometryResult:
        timer = StageTimer()
        self.method.reset()
        poses = [np.eye(4)]
        last_motion, last_interval = np.eye(4), NOMINAL_INTERVAL_S
        fallbacks: list[tuple[int, str]] = []
        points = 0
        times = np.asarray(self.sequence.timestamps, dtype=np.float64)
        raw = self.sequence.raw_sweeps and self.method.wants_deskewing()
        bar = tqdm(
            self.frames,
            unit="frame",
            desc=f"{self.method.name} {self.sequence.name}",
            disable=not self.progress,
            dynamic_ncols=True,
        )
        skipped, skipped_s = np.eye(4), 0.0  # fallback motion since the last sweep the method used
        for k, index in enumerate(bar):
            if self.thread_policy is not None:
                self.thread_policy.poll()
            with timer.stage("read"):
                sweep = self.sequence[index]
            points += len(sweep)
            interval = float(times[index] - times[self.frames[k - 1]]) if k else NOMINAL_INTERVAL_S
            if not interval > 0:  # timestamps that do not increase say nothing of the rate
                interval = NOMINAL_INTERVAL_S
            prior = constant_velocity(last_motion, interval / last_interval)
            motion, reason, unusable = None, None, False
            try:
                if len(sweep) < MIN_SWEEP_POINTS:
                    raise SweepUnusable(f"only {len(sweep)} points in the sweep (need {MIN_SWEEP_POINTS})")
                extra = {}
                if raw and self.method.deskews_itself:
                    extra["times"] = azimuth_times(sweep)
                elif raw and k > 0:
                    with timer.stage("deskew"):
                        sweep = deskew(sweep, prior, interval)
                motion = self.method.register(
                    sweep, timer, prior=skipped @ prior, interval_s=skipped_s + interval, **extra
                )
            except SweepUnusable as exc:
                reason, unusable = str(exc), True
            except RegistrationFailed as exc:
                reason = str(exc)
            if k > 0:
                if motion is not None:
                    motion = inverse_pose(skipped) @ motion  # this frame's share of the span
                if reason is None:
                    reason = "no motion returned" if motion is None else self.guard.check(motion, interval)
                if reason is not None:
                    log.warning("%s frame %d: %s; using constant velocity", self.sequence.name, index, reason)
                    fallbacks.append((index, reason))
                    motion = prior.copy()
                    if not unusable:  # the method took this sweep: re-anchor it on the fallback
                        self.method.correct(skipped @ motion)
                if unusable:
                    skipped, skipped_s = skipped @ motion, skipped_s + interval
                else:
                    skipped, skipped_s = np.eye(4), 0.0
                poses.append(poses[-1] @ motion)
                last_motion, last_interval = motion, interval
            timer.next_frame()
        return OdometryResult(
            self.sequence,
            self.method,
            self.frames,
            np.stack(poses),
            timer,
            points / max(len(self.frames), 1),
            fallbacks,
        )
