"""Which points make L_tr's ICP targets collapse on a highway? The same pairs registered from the
identity on different inputs.

For pairs spread over a sequence (consecutive sweeps), from the identity: small_gicp's
point-to-plane ICP and the loss's own Gauss-Newton ICP residual (`icp_residual`) on the raw sweep
downsampled to 0.25 m with PCA normals, and `icp_residual` on the config's voxel means (what
training gives it), capped at `preprocess.max_voxels` and uncapped. Prints the median length of
the translation found against the true one. Reads the ground truth: a diagnosis, not training.

    PYTHONPATH=src python scripts/icp_input_probe.py --data ROOT --sequence 05
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import small_gicp
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from probe_inputs import probe_parser, sequence_with_poses  # noqa: E402

from selfvoxelo.config import load_config  # noqa: E402
from selfvoxelo.errors import SelfVoxeLOError  # noqa: E402
from selfvoxelo.geometry import inverse_pose  # noqa: E402
from selfvoxelo.losses.transformation_residual import icp_residual  # noqa: E402
from selfvoxelo.preprocess import preprocess_sweep  # noqa: E402


def downsampled(points: np.ndarray, voxel: float = 0.25):
    cloud = small_gicp.voxelgrid_sampling(points[:, :3].astype(np.float64), voxel, 2)
    tree = small_gicp.KdTree(cloud, 2)
    small_gicp.estimate_normals(cloud, tree, 20, 2)
    return cloud, tree


def translations(prev: np.ndarray, curr: np.ndarray, capped, uncapped) -> dict[str, float]:
    """|t| found by each way of registering prev to curr from the identity (icp_residual with the
    config's steps and match distance, as in training)."""
    iterations, reach = capped.loss.icp_iterations, capped.loss.icp_max_distance
    found = {}
    source, _ = downsampled(prev)
    target, tree = downsampled(curr)
    result = small_gicp.align(
        target,
        source,
        tree,
        np.eye(4),
        registration_type="PLANE_ICP",
        max_correspondence_distance=2.0,
        num_threads=2,
        max_iterations=50,
    )
    found["small_gicp plane ICP, raw 0.25 m"] = np.linalg.norm(np.asarray(result.T_target_source)[:3, 3])
    p, q, n = (
        torch.tensor(a[:, :3], dtype=torch.float32) for a in (source.points(), target.points(), target.normals())
    )
    found["icp_residual, raw 0.25 m"] = float(
        icp_residual(p, q, n, iterations=iterations, max_distance=reach).translation.norm()
    )
    for name, config in (("voxel means", capped), ("voxel means, no cap", uncapped)):
        a, b = (preprocess_sweep(torch.from_numpy(s), config.preprocess).features for s in (prev, curr))
        residual = icp_residual(a[:, :3], b[:, :3], b[:, 3:6], iterations=iterations, max_distance=reach)
        found[f"icp_residual, {name} ({len(b)})"] = float(residual.translation.norm())
    return found


def main() -> None:
    parser = probe_parser(__doc__, "05")
    parser.add_argument("--config", default="small")
    parser.add_argument("--pairs", type=int, default=15)
    args = parser.parse_args()
    torch.set_num_threads(2)
    try:
        capped = load_config(args.config)
        uncapped = capped.model_copy(update={"preprocess": capped.preprocess.model_copy(update={"max_voxels": 10**7})})
        sequence = sequence_with_poses(args.data, args.sequence)
        rows: dict[str, list[float]] = {}
        truth = []
        for k in np.linspace(0, len(sequence) - 2, args.pairs).astype(int):
            motion = inverse_pose(sequence.poses[k + 1]) @ sequence.poses[k]
            truth.append(np.linalg.norm(motion[:3, 3]))
            for name, value in translations(sequence[k], sequence[k + 1], capped, uncapped).items():
                rows.setdefault(name.split(" (")[0], []).append(value)
        print(
            f"sequence {args.sequence}, {args.pairs} consecutive pairs from the identity; true |t| median "
            f"{np.median(truth):.2f} m"
        )
        print("| input and solver | found |t| m (median) | error of |t| m (median) |\n|---|---|---|")
        for name, values in rows.items():
            values = np.array(values)
            print(f"| {name} | {np.median(values):.2f} | {np.median(np.abs(values - truth)):.3f} |")
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")


if __name__ == "__main__":
    main()
