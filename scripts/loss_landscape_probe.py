"""Where do the losses put a pair's yaw? Each motion loss along the yaw, at the true translation.

For the turning pairs of a sequence (true yaw at least `--min-yaw` deg), the previous sweep's
voxel means are moved by the true motion with its yaw scaled by s (s = 1: the truth, 0: no yaw),
and L_sr, L_eu (no confidences) and the yaw of L_tr's ICP target from that start are evaluated
for each s. A loss whose minimum sits below s = 1 pulls a network's yaw short of the truth; an
ICP target whose yaw is not 1 at every start does the same to L_tr and L_fs. Reads the ground
truth: a diagnosis, not part of training.

    PYTHONPATH=src python scripts/loss_landscape_probe.py --data ROOT --sequence 03
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from probe_inputs import probe_parser, sequence_with_poses  # noqa: E402

from selfvoxelo.config import load_config  # noqa: E402
from selfvoxelo.errors import SelfVoxeLOError  # noqa: E402
from selfvoxelo.geometry import inverse_pose, so3_exp  # noqa: E402
from selfvoxelo.geometry.torch_ops import transform_points  # noqa: E402
from selfvoxelo.losses.correspondence import nearest_neighbors  # noqa: E402
from selfvoxelo.losses.spherical_reprojection import euclidean_loss, spherical_reprojection_loss  # noqa: E402
from selfvoxelo.losses.transformation_residual import icp_residual, rectified_motion  # noqa: E402
from selfvoxelo.preprocess import preprocess_sweep  # noqa: E402

SCALES = np.round(np.arange(0.0, 1.41, 0.1), 2)


def yaw_of(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


def landscape(prev: torch.Tensor, curr: torch.Tensor, normals: torch.Tensor, truth: np.ndarray, cfg) -> np.ndarray:
    """[len(SCALES), 3]: L_sr, L_eu and the ICP target's yaw / the true yaw, at each yaw scale."""
    yaw = yaw_of(truth[:3, :3])
    t = torch.tensor(truth[:3, 3], dtype=torch.float32)
    rows = []
    for s in SCALES:
        R = torch.tensor(so3_exp(np.array([0.0, 0.0, (s - 1.0) * yaw])) @ truth[:3, :3], dtype=torch.float32)
        moved = transform_points(R, t, prev)
        match = nearest_neighbors(curr, moved)
        residual = icp_residual(moved, curr, normals, iterations=cfg.icp_iterations, max_distance=cfg.icp_max_distance)
        R_star, _ = rectified_motion(R, t, residual)
        rows.append(
            (
                float(spherical_reprojection_loss(curr, moved, match)),
                float(euclidean_loss(curr, moved, match)),
                yaw_of(R_star.double().numpy()) / yaw,
            )
        )
    return np.array(rows)


def main() -> None:
    parser = probe_parser(__doc__, "03")
    parser.add_argument("--config", default="small")
    parser.add_argument("--min-yaw", type=float, default=0.5, help="deg: the pairs that turn at least this much")
    parser.add_argument("--pairs", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(2)
    try:
        config = load_config(args.config)
        sequence = sequence_with_poses(args.data, args.sequence)
        truths = [inverse_pose(sequence.poses[k + 1]) @ sequence.poses[k] for k in range(len(sequence) - 1)]
        turning = [k for k, T in enumerate(truths) if abs(np.degrees(yaw_of(T[:3, :3]))) >= args.min_yaw]
        if not turning:
            raise SelfVoxeLOError(f"sequence {args.sequence} has no pair turning {args.min_yaw} deg or more")
        chosen = [turning[i] for i in np.linspace(0, len(turning) - 1, min(args.pairs, len(turning))).astype(int)]
        results = []
        for k in chosen:
            prev, curr = (
                preprocess_sweep(torch.from_numpy(sequence[i]), config.preprocess).features for i in (k, k + 1)
            )
            results.append(landscape(prev[:, :3], curr[:, :3], curr[:, 3:6], truths[k], config.loss))
        results = np.array(results)  # [pairs, scales, 3]
        yaws = [abs(np.degrees(yaw_of(truths[k][:3, :3]))) for k in chosen]
        print(
            f"sequence {args.sequence}: {len(chosen)} of {len(turning)} pairs turning >= {args.min_yaw} deg "
            f"(median {np.median(yaws):.2f} deg), the true translation, yaw scaled by s"
        )
        print("| s | L_sr / L_sr(1) | L_eu / L_eu(1) | ICP target yaw / true (median, 10-90 %) |\n|---|---|---|---|")
        truth_row = int(np.argmin(np.abs(SCALES - 1.0)))
        for i, s in enumerate(SCALES):
            sr = np.median(results[:, i, 0] / results[:, truth_row, 0])
            eu = np.median(results[:, i, 1] / results[:, truth_row, 1])
            lo, mid, hi = np.percentile(results[:, i, 2], [10, 50, 90])
            print(f"| {s:.1f} | {sr:.4f} | {eu:.4f} | {mid:.3f} ({lo:.3f}-{hi:.3f}) |")
        for j, name in ((0, "L_sr"), (1, "L_eu")):
            best = SCALES[np.argmin(results[:, :, j], axis=1)]
            print(
                f"{name}: argmin s per pair median {np.median(best):.2f}, 10-90 % {np.percentile(best, 10):.2f}-"
                f"{np.percentile(best, 90):.2f}"
            )
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")


if __name__ == "__main__":
    main()
