"""Draw a simulated sweep beside a real KITTI sweep, bird's-eye, same scale and colouring.

    python research/sim_vs_kitti.py [--out docs/images/sim_vs_kitti.png]
        [--kitti ../shared/data/kitti_sweeps] [--profile urban] [--seed 7] [--frame 150]

The simulated sweep is the default sensor in the default town (agents included); the real one is
KITTI 07's first sweep. Each panel shows 10 s of its trajectory where there is one.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from selfvoxelo.datasets import open_dataset
from selfvoxelo.evaluation.birdseye import Panel, render
from selfvoxelo.geometry import inverse_pose
from selfvoxelo.simulation import SequenceSimulator, SimulationConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs/images/sim_vs_kitti.png"))
    parser.add_argument("--kitti", type=Path, default=Path("../shared/data/kitti_sweeps"), help="the real KITTI sample")
    parser.add_argument("--profile", default="urban")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--frame", type=int, default=150)
    parser.add_argument("--color", default="height", choices=["height", "reflectance"])
    args = parser.parse_args()

    sim = SequenceSimulator(args.seed, 0, args.frame + 51, SimulationConfig(profile=args.profile))
    sweep = sim.sweep(args.frame)
    window = slice(max(args.frame - 50, 0), args.frame + 51)
    simulated = Panel(
        sweep.points,
        f"simulated HDL-64E, {args.profile} (seed {args.seed}, sweep {args.frame}): {len(sweep.points)} points",
        inverse_pose(sim.poses[args.frame]) @ sim.poses[window],
    )
    kitti = open_dataset(args.kitti, "07")
    real = kitti[0]
    trajectory = inverse_pose(kitti.poses[0]) @ kitti.poses if kitti.poses is not None else None
    panels = [simulated, Panel(real, f"real KITTI 07, sweep 0: {len(real)} points", trajectory)]
    render(args.out, panels, colour_by=args.color, extent=50.0, resolution=0.1, dpi=80)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.0f} KB)")


if __name__ == "__main__":
    main()
