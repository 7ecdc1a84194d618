"""Can a net be judged without ground truth by how much point-to-plane ICP would correct it?

For each estimated trajectory (a benchmark's `runs/net/SEQ/SEQ.txt`), every `--every`-th frame's
motion is scored by `evaluation/icp_agreement.py` in `small`'s voxel grid: the mean displacement of
ICP's remaining correction (that frame's disagreement in metres) and its yaw. It prints each trajectory's median disagreement and mean
heading correction (a bias, which accumulates into drift) beside its t_rel (read from the run's
metrics.json, the only thing here that came from the ground truth), and the rank correlations of
the disagreement and of the bias's size with t_rel over the trajectories.

    PYTHONPATH=src python scripts/icp_agreement_probe.py --data ROOT --sequence 03 RUN/.../03.txt ...
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "scripts"))
sys.path.insert(0, str(REPO / "src"))

from probe_inputs import probe_parser  # noqa: E402

from selfvoxelo.config import load_config  # noqa: E402
from selfvoxelo.datasets import open_dataset  # noqa: E402
from selfvoxelo.errors import SelfVoxeLOError  # noqa: E402
from selfvoxelo.evaluation.icp_agreement import icp_correction  # noqa: E402
from selfvoxelo.preprocess import voxelize_sweeps  # noqa: E402


def spearman(a, b) -> float:
    rank = lambda v: np.argsort(np.argsort(v))  # noqa: E731
    return float(np.corrcoef(rank(np.asarray(a)), rank(np.asarray(b)))[0, 1])


def main() -> None:
    parser = probe_parser(__doc__, "03")
    parser.add_argument("estimates", type=Path, nargs="+", help="KITTI poses files beside their metrics.json")
    parser.add_argument("--every", type=int, default=5, help="score every n-th frame")
    args = parser.parse_args()
    try:
        sequence = open_dataset(args.data, args.sequence)
        cfg = load_config("small").preprocess
        frames = range(args.every, len(sequence), args.every)
        sweeps = {t: voxelize_sweeps([sequence[t]], cfg, "cpu") for f in frames for t in (f - 1, f)}
        rows = []
        for path in args.estimates:
            poses = sequence.read_estimate(path)
            t_rel = json.loads((path.parent / "metrics.json").read_text())["sequences"][sequence.name]["t_rel"]
            corrections = [
                icp_correction(
                    sweeps[f - 1].points, sweeps[f].points, sweeps[f].normals, np.linalg.inv(poses[f - 1]) @ poses[f]
                )
                for f in frames
            ]
            values = np.array([(c.displacement_m, c.yaw_deg) for c in corrections])
            rows.append((str(path), float(np.median(values[:, 0])), float(np.mean(values[:, 1])), t_rel))
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")
    print(f"{len(frames)} frames of sequence {sequence.name}\n")
    print("| estimate | median disagreement cm | heading correction deg a frame | t_rel % |\n|---|---|---|---|")
    for name, median, bias, t_rel in sorted(rows, key=lambda r: r[3]):
        print(f"| {name} | {100 * median:.2f} | {bias:+.4f} | {t_rel:.2f} |")
    t_rels = [r[3] for r in rows]
    if len(rows) < 3:
        return
    print(
        f"\nrank correlation with t_rel: disagreement {spearman([r[1] for r in rows], t_rels):.2f}, "
        f"size of the heading correction {spearman([abs(r[2]) for r in rows], t_rels):.2f}"
    )


if __name__ == "__main__":
    main()
