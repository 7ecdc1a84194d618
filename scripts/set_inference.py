"""Set what a checkpoint's odometry does with its weights, which are not touched: the motion it
reads (`model.motion_readout`: the regression head's, or the rigid fit, 6-DoF or planar, to the
flow heads), how many passes it makes over each pair (`model.refine_passes`), the dtype of
the encoder's levels 1-3 (`model.encoder_dtype`), the Cauchy scale of a robust flow fit
(`model.flow_fit_robust_m`; 0: plain least squares), whether each pair is also read mirrored
(`model.mirror_average`) or backwards (`model.reverse_average`) and which of its weights it reads
(`model.inference_weights`: the moving average training kept with `train.ema_decay`, or the last),
the own yaw taken off its motion (`model.own_yaw_bias_deg`, which training measures through the
passes; 0: none) and how many voxels of a sweep it keeps (`preprocess.inference_max_voxels`; 0:
as many as training kept, `preprocess.max_voxels`).

    PYTHONPATH=src python scripts/set_inference.py CHECKPOINT [--readout {regression,flow_fit,flow_fit_planar}]
        [--refine-passes N] [--encoder-dtype {float32,bfloat16}] [--weights {average,last}] [--own-yaw-deg D]
        [--robust-m M] [--mirror-average {on,off}] [--reverse-average {on,off}] [--max-voxels N]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from selfvoxelo.errors import SelfVoxeLOError  # noqa: E402
from selfvoxelo.model.checkpoint import SECTION_OF, set_inference  # noqa: E402

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--readout", dest="motion_readout", choices=["regression", "flow_fit", "flow_fit_planar"])
    parser.add_argument("--refine-passes", type=int)
    parser.add_argument("--encoder-dtype", choices=["float32", "bfloat16"])
    parser.add_argument("--weights", dest="inference_weights", choices=["average", "last"])
    parser.add_argument("--own-yaw-deg", dest="own_yaw_bias_deg", type=float)
    parser.add_argument("--robust-m", dest="flow_fit_robust_m", type=float)
    parser.add_argument("--mirror-average", choices=["on", "off"])
    parser.add_argument("--reverse-average", choices=["on", "off"])
    parser.add_argument("--max-voxels", dest="inference_max_voxels", type=int)
    args = parser.parse_args()
    keys = {k: v for k, v in vars(args).items() if k != "checkpoint" and v is not None}
    for switch in ("mirror_average", "reverse_average"):
        if switch in keys:
            keys[switch] = keys[switch] == "on"
    if keys.get("inference_max_voxels") == 0:
        keys["inference_max_voxels"] = None
    if not keys:
        parser.error(
            "name --readout, --refine-passes, --encoder-dtype, --weights, --own-yaw-deg, --robust-m, --mirror-average, --reverse-average or --max-voxels"
        )
    try:
        set_inference(args.checkpoint, **keys)
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")
    print(f"{args.checkpoint}: " + ", ".join(f"{SECTION_OF[k]}.{k} = {v}" for k, v in keys.items()))
