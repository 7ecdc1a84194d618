"""Set which motion a checkpoint's odometry reads: the regression head's or the rigid fit (6-DoF or
planar) to the flow heads (`model.motion_readout`); the weights are not touched.

    PYTHONPATH=src python scripts/set_readout.py CHECKPOINT {regression,flow_fit,flow_fit_planar}
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from selfvoxelo.errors import SelfVoxeLOError  # noqa: E402
from selfvoxelo.model.checkpoint import set_readout  # noqa: E402

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("readout", choices=["regression", "flow_fit", "flow_fit_planar"])
    args = parser.parse_args()
    try:
        set_readout(args.checkpoint, args.readout)
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")
    print(f"{args.checkpoint}: model.motion_readout = {args.readout}")
