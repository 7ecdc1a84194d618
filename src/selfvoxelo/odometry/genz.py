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

from pydantic import Field

from .kiss import KissFamilyMethod
from .method import DeskewOptions, register_method


class GenzIcpOptions(DeskewOptions):
    preset: Literal["default", "kitti", "outdoor", "indoor", "corridor", "long_corridor", "newer_college"] = Field(
        "kitti", description="the authors' pretuned parameters (kitti: theirs for KITTI; default: the package's)"
    )


@register_method("genz-icp", GenzIcpOptions, "GenZ-ICP with its authors' KITTI parameters (the genz-icp package)")
class GenzIcpMethod(KissFamilyMethod):
    name = "genz-icp"
    package = "genz_icp"

    def _config(self):
        from genz_icp.config.parser import load_config

        config = load_config(None if self.options.preset == "default" else Path(self.options.preset))
        config.data.deskew = self.options.deskew
        config.registration.max_num_threads = self.runtime.threads
        return config

    def _peer(self, config):
        from genz_icp.genz_icp import GenZICP

        return GenZICP(config)

    def settings(self) -> dict:
        return {"library": f"genz-icp {version('genz-icp')}", "genz_icp_config": self._config().model_dump()}
