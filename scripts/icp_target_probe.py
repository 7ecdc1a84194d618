"""How good are L_tr's targets on a sequence? The ICP residual of training, from a given start.

For pairs of a sequence (consecutive or `--skip` apart) it runs the loss's point-to-plane ICP
residual (`loss.icp_iterations` Gauss-Newton steps, matches within `loss.icp_max_distance`) on
the voxel means, from the previous sweep moved by a share of the true translation (0: the
identity, where a young network starts), and prints the target translation t* against the
truth. Reads the ground truth: a diagnosis, not part of training. `--no-ground` leaves out voxels
whose normal is within about 37 deg of vertical, to see whether the ground alone holds the
targets back. With `--checkpoint`, each pair starts where that network puts it instead (its flow
fit, as training fits it, at training's voxel cap), and the target is the objective's own
(`SelfSupervisedLoss.rectified`, with the network's confidences where the loss uses them): is a
net that reads a step short taught the step, or its own reading?

    PYTHONPATH=src python scripts/icp_target_probe.py --data ROOT --sequence 05 --start 0 0.5
    PYTHONPATH=src python scripts/icp_target_probe.py --data ROOT --sequence 04 --skip 1 --checkpoint C
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from probe_inputs import probe_parser, sequence_with_poses  # noqa: E402

from selfvoxelo.config import LossConfig, load_config  # noqa: E402
from selfvoxelo.errors import SelfVoxeLOError  # noqa: E402
from selfvoxelo.geometry import inverse_pose  # noqa: E402
from selfvoxelo.losses import SelfSupervisedLoss  # noqa: E402
from selfvoxelo.losses.transformation_residual import icp_residual  # noqa: E402
from selfvoxelo.model.checkpoint import load_model  # noqa: E402
from selfvoxelo.preprocess import preprocess_sweep, voxelize_sweeps  # noqa: E402
from selfvoxelo.training.objective_module import pair_inputs, scored_motion  # noqa: E402

GROUND_NZ = 0.8  # |n_z| above this counts as ground


def target_errors(sequence, config, skip: int, start_share: float, no_ground: bool, pairs: int) -> np.ndarray:
    """[pairs, 2, 3]: the true translation and the ICP target's, for pairs spread over the sequence."""
    cfg = config.loss
    rows = []
    for k in np.linspace(0, len(sequence) - 1 - skip, pairs).astype(int):
        prev, curr = (
            preprocess_sweep(torch.from_numpy(sequence[i]), config.preprocess).features for i in (k, k + skip)
        )
        if no_ground:
            prev, curr = prev[prev[:, 5].abs() < GROUND_NZ], curr[curr[:, 5].abs() < GROUND_NZ]
        truth = inverse_pose(sequence.poses[k + skip]) @ sequence.poses[k]  # x_curr = truth x_prev
        start = torch.tensor(start_share * truth[:3, 3], dtype=torch.float32)
        residual = icp_residual(
            prev[:, :3] + start,
            curr[:, :3],
            curr[:, 3:6],
            iterations=cfg.icp_iterations,
            max_distance=cfg.icp_max_distance,
        )
        target = residual.rotation.double() @ start.double() + residual.translation.double()
        rows.append((truth[:3, 3], target.numpy()))
    return np.array(rows)


def net_target_errors(sequence, net, loss: LossConfig, skip: int, pairs: int) -> np.ndarray:
    """[pairs, 3, 3]: the true translation, the network's (the motion the losses score, in training
    mode) and the objective's ICP-rectified target from there."""
    objective = SelfSupervisedLoss(loss)
    rows = []
    for k in np.linspace(0, len(sequence) - 1 - skip, pairs).astype(int):
        prev, curr = (voxelize_sweeps([sequence[i]], net.config.preprocess) for i in (k, k + skip))
        truth = inverse_pose(sequence.poses[k + skip]) @ sequence.poses[k]
        with torch.no_grad():
            out = net(prev, curr)
            R, t = scored_motion(out, loss.motion, 1)
            [pair] = pair_inputs(prev, curr, out.confidence_prev, out.confidence_curr, R, t)
            _, target = objective.rectified(pair)
        rows.append((truth[:3, 3], t[0].double().numpy(), target.double().numpy()))
    return np.array(rows)


def main() -> None:
    parser = probe_parser(__doc__, "05")
    parser.add_argument("--config", default="small")
    parser.add_argument("--skip", type=int, nargs="+", default=[1, 2], help="frames between the sweeps of a pair")
    parser.add_argument(
        "--start", type=float, nargs="+", default=[0.0, 0.5], help="share of the true translation to start from"
    )
    parser.add_argument("--pairs", type=int, default=15)
    parser.add_argument("--no-ground", action="store_true")
    parser.add_argument("--checkpoint", type=Path, help="start from this network's reading of each pair")
    parser.add_argument("--icp-iterations", type=int, help="Gauss-Newton steps (default: the config's)")
    parser.add_argument("--icp-max-distance", type=float, help="match reach, m (default: the config's)")
    args = parser.parse_args()
    torch.set_num_threads(2)
    overrides = {
        k: v
        for k, v in (("icp_iterations", args.icp_iterations), ("icp_max_distance", args.icp_max_distance))
        if v is not None
    }
    try:
        if args.checkpoint:
            net = load_model(args.checkpoint).train()  # batch statistics, as the losses see the net
            loss = net.config.loss.model_copy(update=overrides)
            sequence = sequence_with_poses(args.data, args.sequence)
            print(
                f"sequence {args.sequence}, {args.pairs} pairs, from {args.checkpoint}'s reading, "
                f"{loss.icp_iterations} steps, matches within {loss.icp_max_distance} m"
            )
            print(
                "| pair | true |t| m | net |t| m | target |t| m | target error m (median, max) |\n|---|---|---|---|---|"
            )
            for skip in args.skip:
                rows = net_target_errors(sequence, net, loss, skip, args.pairs)
                truth, start, target = np.linalg.norm(rows, axis=2).T
                error = np.linalg.norm(rows[:, 2] - rows[:, 0], axis=1)
                print(
                    f"| skip {skip} | {np.median(truth):.2f} | {np.median(start):.2f} | {np.median(target):.2f} | "
                    f"{np.median(error):.3f}, {error.max():.3f} |"
                )
            return
        config = load_config(args.config)
        config = config.model_copy(update={"loss": config.loss.model_copy(update=overrides)})
        sequence = sequence_with_poses(args.data, args.sequence)
        print(
            f"sequence {args.sequence}, {args.pairs} pairs, {config.loss.icp_iterations} steps, matches within "
            f"{config.loss.icp_max_distance} m{', ground left out' if args.no_ground else ''}"
        )
        print(
            "| pair | start (share of truth) | true |t| m | target |t| m | target error m (median, max) |\n|---|---|---|---|---|"
        )
        for skip in args.skip:
            for share in args.start:
                rows = target_errors(sequence, config, skip, share, args.no_ground, args.pairs)
                truth, target = np.linalg.norm(rows, axis=2).T
                error = np.linalg.norm(rows[:, 1] - rows[:, 0], axis=1)
                print(
                    f"| skip {skip} | {share:.1f} | {np.median(truth):.2f} | {np.median(target):.2f} | "
                    f"{np.median(error):.3f}, {error.max():.3f} |"
                )
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")


if __name__ == "__main__":
    main()
