"""Do the flow heads under-read motion where a cell holds no structure?

The `small` net reads its motion from a rigid fit to its flow heads' per-cell flows, every cell
weighted alike, and that motion comes out short (yaw about 0.8 of the truth, README). A cell of
bare ground says nothing about horizontal motion, so a head trained by least squares there should
predict a flow shrunk towards its training mean. This probe, for consecutive pairs of a sequence,
compares each cell's predicted horizontal flow with the true one (from the ground-truth motion)
by the share of its points on steep surfaces (|n_z| < 0.7: walls, poles, cars), and refits the
motion with weights that favour such cells. Reads the ground truth: a diagnosis, not a method.

    PYTHONPATH=src python scripts/flow_shrinkage_probe.py --data ROOT --sequence 03 [--checkpoint C]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from probe_inputs import probe_parser, sequence_with_poses  # noqa: E402

from selfvoxelo.errors import SelfVoxeLOError  # noqa: E402
from selfvoxelo.geometry import inverse_pose  # noqa: E402
from selfvoxelo.model.checkpoint import load_model  # noqa: E402
from selfvoxelo.model.flow import occupied_cells  # noqa: E402
from selfvoxelo.model.flow_fit import planar_fit  # noqa: E402
from selfvoxelo.model.network import ENCODER_STRIDE, stack_pair  # noqa: E402
from selfvoxelo.preprocess import voxelize_sweeps  # noqa: E402

STEEP = 0.7  # |n_z| below this: a steep surface
# How each cell weighs in the refitted motion, from its steep share (each head then normalised).
WEIGHTINGS = {
    "uniform weights (shipped)": torch.ones_like,
    "weights = steep share + 0.05": lambda share: share + 0.05,
    "steep cells only (share >= 0.3)": lambda share: (share >= 0.3).double() + 1e-9,
}


def steep_share(curr, stride: int, H: int, W: int) -> torch.Tensor:
    """Per flow cell, in the flow head's order (sorted cell keys), the point-weighted share of the
    current sweep's voxels on steep surfaces."""
    cells, inverse = occupied_cells(curr, stride, H, W)
    weight = curr.counts.double()
    steep = (curr.normals[:, 2].abs() < STEEP) & (curr.normals.norm(dim=1) > 0.5)
    total = weight.new_zeros(len(cells)).index_add_(0, inverse, weight)
    return weight.new_zeros(len(cells)).index_add_(0, inverse, weight * steep.double()) / total


def slope(pred: np.ndarray, true: np.ndarray) -> float:
    """Least-squares slope of pred against true, both centred."""
    p, t = pred - pred.mean(), true - true.mean()
    return float((p * t).sum() / (t * t).sum())


def main() -> None:
    parser = probe_parser(__doc__, "03")
    parser.add_argument("--checkpoint", type=Path, default=REPO / "models" / "selfvoxelo-small-sim.pt")
    parser.add_argument("--pairs", type=int, default=200)
    args = parser.parse_args()
    torch.set_num_threads(2)
    try:
        net = load_model(args.checkpoint).eval()
        sequence = sequence_with_poses(args.data, args.sequence)
        cells = {"bare (steep share < 0.1)": [], "some structure (0.1-0.3)": [], "structure (>= 0.3)": []}
        truth, yaws = [], {name: [] for name in WEIGHTINGS}
        with torch.no_grad():
            for k in np.linspace(0, len(sequence) - 2, args.pairs).astype(int):
                motion = inverse_pose(sequence.poses[k + 1]) @ sequence.poses[k]  # x_t = R x_{t-1} + t
                R, t = torch.tensor(motion[:3, :3]), torch.tensor(motion[:3, 3])
                prev, curr = (voxelize_sweeps([sequence[i]], net.config.preprocess) for i in (k, k + 1))
                both = net.encode(stack_pair(prev, curr))
                regressed = net.regress(both.bev[:1], both.bev[1:])
                flows = net.flows(regressed, curr)
                truth.append(np.degrees(np.arctan2(motion[1, 0], motion[0, 0])))
                sources, targets, shares = [], [], []
                for flow, s in zip(flows, net.flow_stages):
                    stride = ENCODER_STRIDE * 2 ** (s + 1)
                    H, W = regressed.stage_maps[s].shape[2:]
                    share = steep_share(curr, stride, H, W)
                    centres = flow.centres.double()
                    true = centres - (centres - t) @ R  # x_t - x_{t-1}, x_{t-1} = R^T (x_t - t)
                    pred = flow.flow.double()
                    for name, mask in zip(cells, (share < 0.1, (share >= 0.1) & (share < 0.3), share >= 0.3)):
                        cells[name].append(torch.cat([pred[mask, :2], true[mask, :2]], 1).numpy())
                    sources.append(centres - pred)
                    targets.append(centres)
                    shares.append(share)
                sources, targets = torch.cat(sources), torch.cat(targets)
                one_pair = torch.zeros(len(sources), dtype=torch.long)
                for name, weighting in WEIGHTINGS.items():
                    raw = [weighting(share) for share in shares]
                    # every head the same total weight, as motion_from_flows gives them
                    w = torch.cat([r / r.sum() / len(raw) for r in raw])
                    Rf, _ = planar_fit(sources, targets, w, one_pair, 1)
                    yaws[name].append(np.degrees(torch.atan2(Rf[0, 1, 0], Rf[0, 0, 0]).item()))
        print(f"{args.checkpoint.name} on sequence {args.sequence}, {args.pairs} consecutive pairs")
        print("| cells | share of cells | flow x slope | flow y slope | flow rms error m |\n|---|---|---|---|---|")
        n_all = sum(len(np.concatenate(v)) for v in cells.values())
        for name, rows in cells.items():
            a = np.concatenate(rows)
            rms = np.sqrt(((a[:, :2] - a[:, 2:]) ** 2).sum(1).mean())
            print(
                f"| {name} | {len(a) / n_all:.2f} | {slope(a[:, 0], a[:, 2]):.3f} | {slope(a[:, 1], a[:, 3]):.3f} "
                f"| {rms:.3f} |"
            )
        truth = np.array(truth)
        print("\n| motion read with | yaw slope | yaw rms error deg |\n|---|---|---|")
        for name, values in yaws.items():
            values = np.array(values)
            print(f"| {name} | {slope(values, truth):.3f} | {np.sqrt(((values - truth) ** 2).mean()):.3f} |")
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")


if __name__ == "__main__":
    main()
