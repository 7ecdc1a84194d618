"""MAD-ICP (Ferrari et al., RA-L 2024): point-to-plane ICP on kd-trees whose leaves carry normals,
against a map of a few keyframes; installed from source with `make mad-icp` (no wheel exists).

Run as its authors run KITTI: their `default` parameters, their KITTI ranges (0.7-120 m), four
keyframes. On raw sweeps it deskews them itself (its `deskew` flag: points sorted by azimuth, at
the velocity of its last two poses), as its configs for raw datasets do; on KITTI's compensated
sweeps it does not, as its KITTI config says. Its KITTI-only vertical-angle correction is the KITTI
loader's `vertical_correction_deg` here, so that every method reads the same points.
"""

from __future__ import annotations

from importlib.metadata import version

import numpy as np
from pydantic import Field

from ..extras import require
from .deskew import SWEEP_PERIOD_S
from .method import NOMINAL_INTERVAL_S, DeskewOptions, OdometryMethod, Runtime, SweepUnusable, register_method
from .pipeline import MIN_SWEEP_POINTS
from .timing import StageTimer

HOW_TO_INSTALL = "make mad-icp (it builds from source; Debian: apt install libeigen3-dev)"


class MadIcpOptions(DeskewOptions):
    min_range_m: float = Field(0.7, ge=0.0, description="nearer points are dropped (the authors' KITTI value)")
    max_range_m: float = Field(120.0, gt=0.0, description="farther points are dropped (the authors' KITTI value)")
    b_max_m: float = Field(0.2, gt=0.0, description="largest leaf of its kd-trees")
    b_min_m: float = Field(0.1, gt=0.0, description="a node flatter than this passes its normal down")
    b_ratio: float = Field(0.02, gt=0.0, description="growth of the search radius in data association")
    p_th: float = Field(0.8, gt=0.0, le=1.0, description="a sweep matched to less than this share updates the map")
    rho_ker_m: float = Field(0.1, gt=0.0, description="Huber threshold of its ICP")
    keyframes: int = Field(4, ge=1, description="keyframes in its local map")


@register_method("mad-icp", MadIcpOptions, "MAD-ICP with its authors' KITTI parameters (make mad-icp)")
class MadIcpMethod(OdometryMethod):
    name = "mad-icp"
    deskews_itself = True

    def __init__(self, options: MadIcpOptions | None = None, runtime: Runtime | None = None):
        super().__init__(options or MadIcpOptions(), runtime)
        require("mad_icp", "", f"method {self.name}", HOW_TO_INSTALL)
        self.reset()

    def settings(self) -> dict:
        return {"library": f"mad-icp {version('mad-icp')}", "parameters": "the authors' default.cfg and kitti.cfg"}

    def reset(self) -> None:
        self._pipeline = None
        self._last_pose = None

    def _start(self, deskew: bool):
        from mad_icp.src.pybind.pypeline import Pipeline

        o = self.options
        return Pipeline(
            1.0 / SWEEP_PERIOD_S,
            deskew,
            o.b_max_m,
            o.rho_ker_m,
            o.p_th,
            o.b_min_m,
            o.b_ratio,
            o.keyframes,
            self.runtime.threads,
            False,  # not its anytime real-time mode: every sweep is registered in full
        )

    def register(
        self,
        points: np.ndarray,
        timer: StageTimer,
        prior: np.ndarray | None = None,
        interval_s: float = NOMINAL_INTERVAL_S,
        times: np.ndarray | None = None,
    ) -> np.ndarray | None:
        from mad_icp.src.pybind.pypeline import VectorEigen3d

        o = self.options
        xyz = points[:, :3].astype(np.float64)
        ranges = np.linalg.norm(xyz, axis=1)
        xyz = xyz[(ranges >= o.min_range_m) & (ranges <= o.max_range_m)]
        if len(xyz) < MIN_SWEEP_POINTS:
            raise SweepUnusable(f"only {len(xyz)} points within {o.min_range_m}-{o.max_range_m} m")
        if self._pipeline is None:  # raw sweeps come with times: then MAD-ICP deskews them
            self._pipeline = self._start(o.deskew and times is not None)
            self._stamp = 0.0
        self._stamp += interval_s
        with timer.stage("registration"):
            self._pipeline.compute(self._stamp, VectorEigen3d(xyz))
        pose = np.asarray(self._pipeline.currentPose())
        previous, self._last_pose = self._last_pose, pose
        return None if previous is None else np.linalg.inv(previous) @ pose
