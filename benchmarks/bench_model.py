"""The network's runtime table (as the paper's Table 5) on real KITTI sweeps, for each config:
voxelisation, voxel feature extraction, odometry regression, total per frame, and one training
step (forward + backward of a pair). Targets, paper config, 2 CPU cores: inference <= 250 ms per
pair (a new frame against the cached previous one), training step <= 1.5 s. The per-frame and pair
totals make the config's refinement passes (`model.refine_passes`; the paper config makes one)
and, where it says so, read each pair mirrored too (`model.mirror_average`).
The encoder and per-frame rows are timed again with `model.encoder_dtype: bfloat16` (levels 1-3 of
the encoder in bfloat16 at inference; training is float32 either way).

The training step is timed twice: with a STAND-IN loss (squared translation + (1 - q_w) + mean
confidences + mean squared flows: the network's own cost, every output in the backward) and with
the paper's objective from `selfvoxelo.losses` (L_sr + L_ra + L_tr + L_fs, default LossConfig, its
nearest neighbours and ICP included).

    python benchmarks/bench_model.py [--threads 2] [--device cpu] [--configs paper small]
"""

from __future__ import annotations

import multiprocessing

import torch
from harness import PeakMemory, kitti_sweeps, machine_line, median_ms, parse_args, print_table

from selfvoxelo.config import load_config
from selfvoxelo.datasets import open_dataset
from selfvoxelo.inference import MotionPredictor
from selfvoxelo.losses import SelfSupervisedLoss
from selfvoxelo.model import build_model
from selfvoxelo.preprocess import voxelize_sweeps
from selfvoxelo.training.objective_module import pair_inputs

# The paper's Table 5 (Xeon E5-2697A v4 + Tesla V100), ms.
PAPER_MS = {"voxelisation": 0.7, "voxel feature extraction": 65.8, "odometry regression": 21.9, "total per frame": 88.4}


def stand_in_loss(out) -> torch.Tensor:
    return (
        out.translation.square().sum()
        + (1 - out.quaternion[:, 0]).sum()
        + out.confidence_prev.mean()
        + out.confidence_curr.mean()
        + sum(f.flow.square().mean() for f in out.flows)
    )


def paper_loss(objective: SelfSupervisedLoss, prev, curr, out) -> torch.Tensor:
    pairs = pair_inputs(prev, curr, out.confidence_prev, out.confidence_curr, out.rotation, out.translation)
    return objective(pairs, out.flows)["total"]


def measure(name: str, root: str, threads: int, device: str, repeats: int) -> list[list]:
    """One config's rows, in its own process so that its peak memory is its own (memory a previous
    config freed would otherwise be reused unseen)."""
    torch.set_num_threads(threads)
    device = torch.device(device)
    cuda = device.type == "cuda"
    sync = torch.cuda.synchronize if cuda else None
    seq = open_dataset(root, "07")
    prev_raw, curr_raw = seq[0], seq[1]
    config = load_config(name)
    torch.manual_seed(0)
    net = build_model(config, device)
    predictor = MotionPredictor(net)
    reading = config.inference_preprocess()  # odometry's voxel cap; training keeps max_voxels
    prev = voxelize_sweeps([prev_raw], reading, device)
    curr = voxelize_sweeps([curr_raw], reading, device)
    train_prev = voxelize_sweeps([prev_raw], config.preprocess, device)
    train_curr = voxelize_sweeps([curr_raw], config.preprocess, device)

    def timed(fn, n=repeats):
        return median_ms(fn, n, sync=sync)[0]

    net.eval()
    with torch.no_grad(), PeakMemory(cuda) as inference_memory:
        voxelise = timed(lambda: voxelize_sweeps([curr_raw], reading, device))
        encode = timed(lambda: net.encode(curr))
        encoded_prev, encoded_curr = predictor.encode(prev_raw), predictor.encode(curr_raw)
        read = timed(lambda: predictor.read_once(encoded_prev, encoded_curr))
        frame = timed(lambda: predictor.motion(encoded_prev, predictor.encode(curr_raw)))
        pair = timed(lambda: predictor.predict(prev_raw, curr_raw))
        low = predictor.with_settings(encoder_dtype="bfloat16")
        encode16 = timed(lambda: net.encode(curr, torch.bfloat16))
        frame16 = timed(lambda: low.motion(encoded_prev, low.encode(curr_raw)))

    net.train()

    objective = SelfSupervisedLoss().to(device)

    def step(loss):
        net.zero_grad(set_to_none=True)
        loss(net(train_prev, train_curr)).backward()

    with PeakMemory(cuda) as train_memory:
        train = timed(lambda: step(stand_in_loss), max(3, repeats // 2))
    with PeakMemory(cuda) as paper_memory:
        train_paper = timed(
            lambda: step(lambda out: paper_loss(objective, train_prev, train_curr, out)), max(3, repeats // 2)
        )

    def peak(m):
        return m.cuda_peak_mb if cuda else m.peak_mb

    voxels, train_voxels = (
        f"{a.features.shape[0]}+{b.features.shape[0]}" for a, b in ((prev, curr), (train_prev, train_curr))
    )
    settings = config.inference
    n = settings.refine_passes
    # each pass after the first encodes the moved sweep again; read mirrored, each encoding is of 2
    passes = (
        f"{n} pass{'es' if n > 1 else ''}"
        + (", mirrored too" if settings.mirror_average else "")
        + (", backwards too" if settings.reverse_average else "")
    )

    def row(label, ms, paper_key=None, memory="", voxels=voxels):
        return [name, label, ms, PAPER_MS.get(paper_key, ""), memory, voxels]

    return [
        row("voxelisation (normals + voxel means)", voxelise, "voxelisation"),
        row("voxel feature extraction (encoder, 1 sweep)", encode, "voxel feature extraction"),
        row(f"odometry regression ({encoded_curr.voxels.batch_size} cop(ies) a sweep)", read, "odometry regression"),
        row(f"total per frame (previous BEV cached, {passes})", frame, "total per frame", peak(inference_memory)),
        row("encoder, 1 sweep, bfloat16 levels 1-3", encode16, "voxel feature extraction"),
        row(f"total per frame, encoder bfloat16 ({passes})", frame16, "total per frame"),
        row(f"pair from raw sweeps (both encoded, {passes})", pair),
        row("training step (fwd + bwd of a pair, stand-in loss)", train, None, peak(train_memory), train_voxels),
        row("training step (fwd + bwd of a pair, paper losses)", train_paper, None, peak(paper_memory), train_voxels),
    ]


def amx_available() -> bool:
    try:
        return "amx_bf16" in open("/proc/cpuinfo").read()
    except OSError:
        return False


def main() -> None:
    args = parse_args(
        __doc__, repeats=5, extra=lambda p: p.add_argument("--configs", nargs="+", default=["paper", "small"])
    )
    root = kitti_sweeps()
    rows = []
    spawn = multiprocessing.get_context("spawn")
    for name in args.configs:
        with spawn.Pool(1) as pool:
            rows += pool.apply(measure, (name, str(root), args.threads, args.device, args.repeats))
    memory = "peak CUDA MB" if args.device.startswith("cuda") else "peak MB (RSS added)"
    print_table(
        f"Network runtime, KITTI 07 sweeps 0 -> 1; {machine_line()}, {args.device}",
        ["config", "module", "ms", "paper ms (V100)", memory, "voxels prev+curr"],
        rows,
    )
    print("targets (paper config, 2 CPU cores): total per frame <= 250 ms, training step <= 1500 ms")
    print(
        "bfloat16 rows: model.encoder_dtype bfloat16, the same weights; its matmuls are fast where the CPU has "
        f"AMX (this one: {'yes' if amx_available() else 'no'}) or on a recent GPU"
    )


if __name__ == "__main__":
    main()
