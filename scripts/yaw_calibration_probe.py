"""Can ICP calibrate a net's yaw without ground truth? Fit the yaw ICP corrects it to on one town,
apply that to the net's trajectory of another town, and score the result.

On the calibration town (`--calibrate`, opened without its poses) the checkpoint predicts every
`--every`-th pair of the first `--frames`, point-to-plane ICP corrects each prediction
(evaluation/icp_agreement.py), and least squares fits corrected yaw = k x net yaw + b. The estimate
of `--sequence` (a benchmark's `runs/net/SEQ/SEQ.txt` from the same checkpoint) then has each
motion's yaw replaced by k x yaw + b (and, in further rows, by k x yaw, and by yaw + the mean correction) and
is scored against the sequence's ground truth, beside the fit of the net's yaw against the truth
there, which a perfect calibration would invert. A probe, not a method: the scoring reads the truth.

    PYTHONPATH=src python scripts/yaw_calibration_probe.py --data ROOT --calibrate 04 --sequence 03 \
        --checkpoint C --estimate RUN/eval/runs/net/03/03.txt
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "scripts"))
sys.path.insert(0, str(REPO / "src"))

from error_decomposition import frame_motions, kitti_scores, with_yaw, yaw_fit, yaw_of  # noqa: E402
from probe_inputs import probe_parser, sequence_with_poses  # noqa: E402

from selfvoxelo.datasets import open_dataset  # noqa: E402
from selfvoxelo.errors import SelfVoxeLOError  # noqa: E402
from selfvoxelo.evaluation.icp_agreement import icp_correction  # noqa: E402
from selfvoxelo.odometry.network import NetworkOdometry  # noqa: E402
from selfvoxelo.odometry.timing import StageTimer  # noqa: E402


def icp_yaws(sequence, checkpoint: Path, frames: range) -> tuple[np.ndarray, np.ndarray]:
    """(net yaw, ICP-corrected yaw) in radians of the pose-graph motions of the pairs ending at `frames`."""
    method = NetworkOdometry(checkpoint=checkpoint)
    timer = StageTimer()
    net, corrected = [], []
    for t in frames:
        motion, prev, curr = method.pair_motion(sequence[t - 1], sequence[t], timer)
        correction = icp_correction(prev.points, curr.points, curr.normals, motion)
        net.append(float(yaw_of(motion[None])[0]))
        corrected.append(net[-1] - np.radians(correction.yaw_deg))  # corrected = motion inv(C); yaws about z add
    return np.array(net), np.array(corrected)


def main() -> None:
    parser = probe_parser(__doc__, "03")
    parser.add_argument("--calibrate", required=True, help="sequence to calibrate on (its poses are not read)")
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--estimate", type=Path, required=True, help="the checkpoint's KITTI poses file of --sequence")
    parser.add_argument("--every", type=int, default=4)
    parser.add_argument("--frames", type=int, default=400)
    args = parser.parse_args()
    try:
        calibration = open_dataset(args.data, args.calibrate, ground_truth=False)
        sequence = sequence_with_poses(args.data, args.sequence)
        truth = frame_motions(sequence.poses)
        estimate = frame_motions(sequence.read_estimate(args.estimate))
        net, corrected = icp_yaws(
            calibration, args.checkpoint, range(1, min(len(calibration), args.frames), args.every)
        )
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")
    k, b = np.polyfit(net, corrected, 1)
    offset = float(np.mean(corrected - net))
    slope, true_offset = yaw_fit(truth, estimate)
    print(
        f"calibration on {calibration.name} ({len(net)} pairs, no ground truth): corrected yaw = {k:.3f} x net "
        f"{np.degrees(b):+.4f} deg; mean correction {np.degrees(offset):+.4f} deg a frame"
    )
    print(
        f"on {sequence.name} against the truth: net yaw = {slope:.3f} x true {true_offset:+.4f} deg a frame "
        f"(the inverse: {1 / slope:.3f} x net {-true_offset / slope:+.4f})\n"
    )
    yaw = yaw_of(estimate)
    print(f"| {sequence.name}'s motions | t_rel % | r_rel deg/100 m |\n|---|---|---|")
    for name, motions in [
        ("as estimated", estimate),
        ("yaw calibrated, k x yaw + b", with_yaw(estimate, k * yaw + b)),
        ("the slope alone, k x yaw", with_yaw(estimate, k * yaw)),
        ("yaw + the mean correction", with_yaw(estimate, yaw + offset)),
        ("true yaw", with_yaw(estimate, yaw_of(truth))),
    ]:
        scores = kitti_scores(truth, motions)
        print(f"| {name} | {scores['t_rel']:.2f} | {scores['r_rel']:.2f} |")


if __name__ == "__main__":
    main()
