"""Several runs' trajectories of one sequence over its ground truth in one top view (LiDAR frame),
as `selfvoxelo benchmark` plots the runs it makes itself: for a figure whose methods were run by
different commands (each run's KITTI poses file, camera frame).

    PYTHONPATH=src python scripts/plot_runs.py --data ROOT --sequence 01 --out F.png \
        net=RUN_A/runs/net/01/01.txt kiss-icp=RUN_B/runs/kiss-icp/01/01.txt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from selfvoxelo.datasets import open_dataset  # noqa: E402
from selfvoxelo.errors import SelfVoxeLOError  # noqa: E402
from selfvoxelo.evaluation.plots import LIDAR_PLANE, plot_trajectories  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="dataset root with the sequence's ground truth")
    parser.add_argument("--sequence", required=True)
    parser.add_argument("--out", type=Path, required=True, help="PNG to write")
    parser.add_argument("runs", nargs="+", metavar="NAME=POSES", help="a label and its KITTI poses file")
    args = parser.parse_args(argv)
    try:
        seq = open_dataset(args.data, args.sequence)
        estimates = {}
        for run in args.runs:
            name, sep, path = run.partition("=")
            if not sep or not name or not path:
                raise SelfVoxeLOError(f"{run}: expected NAME=POSES")
            estimates[name] = seq.read_estimate(path)
        plot_trajectories(
            args.out, seq.poses, estimates, title=f"sequence {seq.name} (LiDAR frame, top view)", plane=LIDAR_PLANE
        )
    except SelfVoxeLOError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
