"""A simulated Velodyne HDL-64E driving through procedural towns, with exact ground truth.

Modules, one idea each: `random_streams` (determinism), `profiles` (what makes a town urban,
suburban, a highway or mixed), `terrain`, `road_grid` (the road network), `route` (the ego car's
path), `trajectory` (speed, stops, 6-DoF poses), `block_layout` (what stands in a block),
`primitives` and `road_users` (meshes), `tiles` (the lazily tiled static world), `agents` (moving
cars, cyclists, pedestrians), `sensor` (the HDL-64E), `ray_caster` (Embree), `returns` (texture,
detection, noise, reflectance), `simulator` (one sequence, sweep by sweep) and `sequence_writer`
(the KITTI layout on disk).
"""

from ..extras import require

require("trimesh", "sim", "the simulator")

from .profiles import PROFILES, Profile  # noqa: E402
from .sensor import Hdl64, SensorConfig  # noqa: E402
from .sequence_writer import KITTI_PROJECTIONS, KITTI_TR, refuse_existing, write_sequence  # noqa: E402
from .simulator import SequenceSimulator, SimulationConfig, Sweep  # noqa: E402

__all__ = [
    "Hdl64",
    "KITTI_PROJECTIONS",
    "KITTI_TR",
    "PROFILES",
    "Profile",
    "SensorConfig",
    "SequenceSimulator",
    "SimulationConfig",
    "Sweep",
    "refuse_existing",
    "write_sequence",
]
