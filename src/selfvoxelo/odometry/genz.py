"""GenZ-ICP (the pip package, the `[peers]` extra), a fork of KISS-ICP that weighs point-to-plane
against point-to-point residuals by the planarity it sees, so that it slides less in corridors.

Run as its authors run it on KITTI: their pretuned `kitti` parameters by default (`preset`), its
own local map, deskewing raw sweeps itself from the points' times, in KISS-ICP's [0, 1] of the
revolution. The pipeline's fallback cannot re-anchor GenZ-ICP (its pose has no setter), so after
a fallback it goes on from its own estimate; its motions stay relative, so the trajectory does too.
"""

from __future__ import annotations

from importlib.metadata import version
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from ..extras import require
from .kiss import revolution_share, usable_points
from .method import NOMINAL_INTERVAL_S, DeskewOptions, OdometryMethod, Runtime, register_method
from .timing import StageTimer


class GenzIcpOptions(DeskewOptions):
    preset: Literal["default", "kitti", "outdoor", "indoor", "corridor", "long_corridor", "newer_college"] = Field(
        "kitti", description="the authors' pretuned parameters (kitti: theirs for KITTI; default: the package's)"
    )


@register_method("genz-icp", GenzIcpOptions, "GenZ-ICP with its authors' KITTI parameters (the genz-icp package)")
class GenzIcpMethod(OdometryMethod):
    name = "genz-icp"
    deskews_itself = True

    def __init__(self, options: GenzIcpOptions, runtime: Runtime):
        super().__init__(options, runtime)
        require("genz_icp", "peers", "method genz-icp")
        self.reset()

    def _config(self):
        from genz_icp.config.parser import load_config

        config = load_config(None if self.options.preset == "default" else Path(self.options.preset))
        config.data.deskew = self.options.deskew
        config.registration.max_num_threads = self.runtime.threads
        return config

    def settings(self) -> dict:
        return {"library": f"genz-icp {version('genz-icp')}", "genz_icp_config": self._config().model_dump()}

    def reset(self) -> None:
        from genz_icp.genz_icp import GenZICP

        config = self._config()
        self._odometry = GenZICP(config)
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
        xyz = usable_points(points, self._voxel_m, self.runtime.threads)
        before = self._odometry.last_pose.copy()
        with timer.stage("registration"):
            self._odometry.register_frame(xyz, revolution_share(times))
        if not self._seen:
            self._seen = True
            return None
        return np.linalg.inv(before) @ self._odometry.last_pose
