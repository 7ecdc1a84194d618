"""Does averaging a net's motion with its reading of the mirrored pair cancel its heading bias?

Each pair of `--sequence` is predicted as it is and mirrored (y -> -y on both sweeps, the grid is
symmetric about y = 0, so the voxels are mirrored exactly); the mirrored motion is mirrored back
(S M S, S = diag(1, -1, 1)). A net that turned both ways alike would read the same motion twice;
a heading bias of the net's own (a yaw it adds whatever the scene) changes sign under the mirror
and cancels in the average, while a bias the scene causes mirrors with the scene and stays. Prints
the three trajectories' KITTI errors and yaw fits against the truth. A probe, not a method: the
scoring reads the truth.

    PYTHONPATH=src python scripts/mirror_probe.py --data ROOT --sequence 03 --checkpoint C [--frames N]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "scripts"))
sys.path.insert(0, str(REPO / "src"))

from error_decomposition import frame_motions, kitti_scores, path_ratio, yaw_fit  # noqa: E402
from probe_inputs import probe_parser, sequence_with_poses  # noqa: E402

from selfvoxelo.errors import SelfVoxeLOError  # noqa: E402
from selfvoxelo.geometry import MIRROR_Y, mean_motion, mirror_y  # noqa: E402
from selfvoxelo.model import load_model  # noqa: E402
from selfvoxelo.model.network import read_plainly  # noqa: E402
from selfvoxelo.odometry.network import NetworkOdometry  # noqa: E402
from selfvoxelo.odometry.timing import StageTimer  # noqa: E402


def main() -> None:
    parser = probe_parser(__doc__, "03")
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--frames", type=int, default=0, help="first N frames only (0: all)")
    args = parser.parse_args()
    try:
        sequence = sequence_with_poses(args.data, args.sequence)
        n = len(sequence) if not args.frames else min(args.frames, len(sequence))
        # each reads its pairs once: the probe averages them itself (model.mirror_average does so inside)
        direct, flipped = (NetworkOdometry(model=read_plainly(load_model(args.checkpoint))) for _ in range(2))
        timer = StageTimer()
        as_is, mirror_back = [], []
        for t in tqdm(range(n), desc=f"{sequence.name}, as is and mirrored", unit="frame"):
            sweep = sequence[t]
            a, b = direct.register(sweep, timer), flipped.register(mirror_y(sweep), timer)
            if t:
                as_is.append(a)
                mirror_back.append(MIRROR_Y @ b @ MIRROR_Y)
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")
    truth = frame_motions(sequence.poses[:n])
    estimates = {
        "as is": np.array(as_is),
        "mirrored back": np.array(mirror_back),
        "average of the two": np.array([mean_motion(a, b) for a, b in zip(as_is, mirror_back)]),
    }
    print(
        f"| {sequence.name}, {n} frames | t_rel % | r_rel deg/100 m | yaw slope | yaw offset deg a frame | path / true |"
    )
    print("|---|---|---|---|---|---|")
    for name, motions in estimates.items():
        scores, (slope, offset) = kitti_scores(truth, motions), yaw_fit(truth, motions)
        print(
            f"| {name} | {scores['t_rel']:.2f} | {scores['r_rel']:.2f} | {slope:.3f} | {offset:+.4f} | "
            f"{path_ratio(truth, motions):.3f} |"
        )


if __name__ == "__main__":
    main()
