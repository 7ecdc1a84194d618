"""The self-supervised losses on a real KITTI pair (07 sweeps 0 -> 1 at the `paper` config's 40k
voxel means each): the nearest-neighbour search they are built on, L_tr's point-to-plane ICP and
the paper objective's forward (L_sr + L_ra + L_tr + L_fs, default LossConfig) on the outputs of a
random-initialised `paper` network; then a whole training step with those losses (forward and
backward of the pair) for each config, at its training voxel cap. The peer is the same code with
scipy's cKDTree (all cores, the search bounded where the losses bound it) in place of small_gicp's
k-d tree; the two are timed in turn within each repeat.

    python benchmarks/bench_losses.py [--threads 2] [--repeats 9]
"""

from __future__ import annotations

import numpy as np
import torch
from bench_model import paper_loss
from harness import PeakMemory, interleaved_median_ms, kitti_sweeps, machine_line, parse_args, print_table
from scipy.spatial import cKDTree

from selfvoxelo.config import LossConfig, load_config
from selfvoxelo.datasets import open_dataset
from selfvoxelo.losses import SelfSupervisedLoss, correspondence, icp_residual, transformation_residual
from selfvoxelo.model import build_model
from selfvoxelo.preprocess import voxelize_sweeps

LOSS = LossConfig()  # L_tr's default steps and match distance


class ScipyIndex:
    """Peer: correspondence.NeighborIndex's interface on scipy's cKDTree."""

    def __init__(self, reference: torch.Tensor, brute_force: bool | None = None):
        self.tree = cKDTree(np.asarray(reference.detach().cpu(), dtype=np.float64))

    def query(self, points: torch.Tensor, within: float = np.inf) -> tuple[torch.Tensor, torch.Tensor]:
        distance, index = self.tree.query(
            np.asarray(points.detach().cpu(), dtype=np.float64), k=1, workers=-1, distance_upper_bound=within
        )
        found = np.isfinite(distance)
        return torch.from_numpy(np.where(found, index, 0).astype(np.int64)), torch.from_numpy(found)


def with_index(index_class, fn):
    """fn run with the losses' neighbour index swapped for index_class."""

    def run():
        saved = correspondence.NeighborIndex, transformation_residual.NeighborIndex
        correspondence.NeighborIndex = transformation_residual.NeighborIndex = index_class
        try:
            return fn()
        finally:
            correspondence.NeighborIndex, transformation_residual.NeighborIndex = saved

    return run


def pair_and_net(name: str, seq):
    """The pair voxelised at config `name`'s training cap and a random-initialised net of it."""
    config = load_config(name)
    prev, curr = (voxelize_sweeps([seq[i]], config.preprocess, torch.device("cpu")) for i in (0, 1))
    torch.manual_seed(0)
    return prev, curr, build_model(config, torch.device("cpu")).train()


def training_step(name: str, seq) -> tuple:
    """(ours, peer, voxels of a sweep): one training step of config `name` on the pair, as
    bench_model times it, with each neighbour index."""
    prev, curr, net = pair_and_net(name, seq)
    objective = SelfSupervisedLoss()

    def step():
        net.zero_grad(set_to_none=True)
        paper_loss(objective, prev, curr, net(prev, curr)).backward()

    return step, with_index(ScipyIndex, step), len(curr.points)


def main() -> None:
    args = parse_args(__doc__, repeats=9, device=False)
    root = kitti_sweeps()
    seq = open_dataset(root, "07")
    prev, curr, net = pair_and_net("paper", seq)
    with torch.no_grad():
        out = net(prev, curr)
    objective = SelfSupervisedLoss()
    target, moved, normals = curr.points, prev.points, curr.normals  # L_tr moves P_{t-1} onto P_t
    n = len(target)

    def search(index_class):
        return lambda: index_class(target).query(moved, within=LOSS.icp_max_distance)

    def icp():
        return icp_residual(moved, target, normals, iterations=LOSS.icp_iterations, max_distance=LOSS.icp_max_distance)

    def losses():
        return paper_loss(objective, prev, curr, out)

    steps = {
        f"nearest neighbours ({n} queries within {LOSS.icp_max_distance:g} m, index built)": (
            search(correspondence.NeighborIndex),
            search(ScipyIndex),
            n,
        ),
        f"L_tr's point-to-plane ICP ({LOSS.icp_iterations} Gauss-Newton steps)": (icp, with_index(ScipyIndex, icp), n),
        "paper objective, forward (L_sr + L_ra + L_tr + L_fs)": (losses, with_index(ScipyIndex, losses), n),
    }
    for name in ("paper", "small"):
        steps[f"training step, {name} config (fwd + bwd of a pair, paper losses)"] = training_step(name, seq)
    rows = []
    for name, (ours, peer, points) in steps.items():
        with PeakMemory(False) as memory:
            ours()
        ms, peer_ms = interleaved_median_ms([ours, peer], args.repeats)
        rows.append([name, ms, points / ms / 1e3, memory.peak_mb, "scipy cKDTree", peer_ms, f"{peer_ms / ms:.1f}x"])
    print_table(
        f"Losses, KITTI 07 sweeps 0 -> 1 ({len(moved)} + {n} voxel means, paper config; the small config's "
        f"step at its own cap); {machine_line()}",
        ["step", "ms", "Mvoxels/s (a sweep's)", "peak MB (RSS added)", "peer", "peer ms", "peer / ours"],
        rows,
    )


if __name__ == "__main__":
    main()
