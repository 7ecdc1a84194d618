"""The network's speed beside the classic methods on the same CPU, in one run.

Each method runs `selfvoxelo odometry` over the same simulated town, in its own process, for a
few rounds taken in turn, each run just after one of KISS-ICP (this machine's speed drifts by the
minute); its figure is the median over rounds of the run's median ms a frame, and its ratio the
median of its ratios to the KISS-ICP run before it, with their range.
Then one plain reading of the shipped `small` net is taken apart by stage (voxelisation, kernel
maps, convolutions, the BEV projection, regression) and by encoder layer, and both configs'
training steps (forward and backward of a pair, the paper's losses) are timed on the same town.

    python benchmarks/bench_speed.py [--frames 60] [--rounds 3] [--threads 2]

The `paper` row reads an untrained `paper` net: its time does not depend on the weights.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from harness import machine_line, median_ms, print_table

EXE = [sys.executable, "-m", "selfvoxelo"]


def options(*settings: str) -> list[str]:
    """`--option KEY=VALUE` arguments of `odometry`, one pair a setting."""
    return [a for kv in settings for a in ("--option", kv)]


PLAIN = options("refine_passes=1", "mirror_average=false", "reverse_average=false")
TWO_PASSES = options("refine_passes=2", "mirror_average=false")  # the fast reading of docs/model_zoo.md

# (label, method, extra odometry arguments, target as a ratio to KISS-ICP or in ms)
RUNS = [
    ("kiss-icp", "kiss-icp", [], None),
    ("cv+mapping", "cv+mapping", [], None),
    ("net, the shipped model's reading", "net", [], ("x", 2.0)),
    ("net, two passes, not mirrored", "net", TWO_PASSES, ("x", 2.0)),
    ("net, one plain reading", "net", PLAIN, ("x", 1.0)),
    ("net+mapping", "net+mapping", [], ("x", 1.2)),
    ("net+mapping, the network when needed", "net+mapping", options("network=when-needed"), ("x", 1.2)),
    ("net, paper config, one plain reading", "net", ["--checkpoint", "{paper}"], ("ms", 150.0)),
]
TRAINING_TARGET_MS = {"small": 250.0, "paper": 1000.0}


def run_child(args: list[str]) -> float:
    """Run a command; its peak resident MiB, as the kernel kept it for that process alone."""
    with tempfile.TemporaryFile() as errors:  # a file: a full pipe would block the child
        child = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=errors)
        _, status, usage = os.wait4(child.pid, 0)
        if os.waitstatus_to_exitcode(status):
            errors.seek(0)
            raise SystemExit(f"{' '.join(args)} failed:\n{errors.read().decode()}")
    return usage.ru_maxrss / 1024


def untrained_paper_checkpoint(path: Path) -> None:
    import torch

    from selfvoxelo.config import load_config
    from selfvoxelo.model import build_model
    from selfvoxelo.model.checkpoint import save_checkpoint

    torch.manual_seed(0)
    config = load_config("paper")
    save_checkpoint(path, build_model(config))


def methods_table(root: Path, work: Path, frames: int, rounds: int, threads: int) -> list[list]:
    """Each method's median ms, and its ratio to the KISS-ICP run just before it: the median over
    rounds of those paired ratios, and their range (the machine's speed drifts by the minute)."""
    paper = work / "paper.pt"
    untrained_paper_checkpoint(paper)
    times, ratios, peaks = defaultdict(list), defaultdict(list), defaultdict(list)

    def run(label: str, method: str, extra: list[str]) -> float:
        out = work / "runs" / label.replace(" ", "_").replace(",", "").replace("'", "")
        args = [*EXE, "odometry", "--data", str(root), "--sequence", "00", "--method", method]
        args += [a.format(paper=paper) for a in extra]
        args += ["--frames", f"0:{frames}", "--out", str(out), "--quiet", "--overwrite"]
        args += ["--threads", str(threads)]
        peaks[label].append(run_child(args))
        times[label].append(json.loads((out / "timing.json").read_text())["median_total_ms"])
        return times[label][-1]

    for round_ in range(rounds):
        for label, method, extra, _ in RUNS:
            if method == "kiss-icp":
                continue
            kiss = run("kiss-icp", "kiss-icp", [])
            ms = run(label, method, extra)
            ratios[label].append(ms / kiss)
            print(f"round {round_ + 1}: {label} {ms:.1f} ms a frame, KISS-ICP just before {kiss:.1f}", flush=True)
    rows = []
    for label, _, _, target in RUNS:
        ms = statistics.median(times[label])
        wanted = "" if target is None else f"<= {target[1]:g}{'x' if target[0] == 'x' else ' ms'}"
        paired = ratios[label] or [1.0]
        spread = f"{min(paired):.2f}-{max(paired):.2f}" if ratios[label] else ""
        rows.append([label, ms, f"{statistics.median(paired):.2f}x", spread, wanted, max(peaks[label])])
    return rows


def stage_rows(root: Path, threads: int, repeats: int) -> tuple[list[list], list[list], int]:
    """One plain reading of the shipped net on frames 10 -> 11, by stage and by encoder layer."""
    import torch

    from selfvoxelo.datasets import open_dataset
    from selfvoxelo.inference import MotionPredictor
    from selfvoxelo.model.checkpoint import load_model
    from selfvoxelo.model.sparse import tensor
    from selfvoxelo.model.sparse.layers import SparseModule
    from selfvoxelo.zoo import shipped_model

    torch.set_num_threads(threads)
    net = load_model(shipped_model()).eval()
    predictor = MotionPredictor(net).with_settings(refine_passes=1, mirror_average=False, reverse_average=False)
    seq = open_dataset(root, "00")
    previous, current = predictor.encode(seq[10]), seq[11]
    spent = defaultdict(float)  # ms of the latest reading, by what spent it

    def timed_as(name, function):
        def run(*args, **kwargs):
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                spent[name] += (time.perf_counter() - start) * 1e3

        return run

    for name in ("submanifold_map", "strided_map"):
        setattr(tensor, name, timed_as("kernel maps", getattr(tensor, name)))
    layers = [
        (f"level {i}: {type(m).__name__} {m.in_channels}->{m.out_channels}", m)
        for i, level in enumerate(net.encoder.levels)
        for m in level
        if isinstance(m, SparseModule)
    ]
    for label, module in layers:
        module.forward = timed_as(label, module.forward)
    net.encoder.bev_projection.forward = timed_as("BEV projection", net.encoder.bev_projection.forward)

    readings = []
    for _ in range(repeats + 1):
        spent.clear()
        start = time.perf_counter()
        voxels = predictor.voxels(current)
        spent["voxelisation"] = (time.perf_counter() - start) * 1e3
        mid = time.perf_counter()
        encoded = predictor.encode_voxels(current, voxels)
        spent["encoder"] = (time.perf_counter() - mid) * 1e3
        mid = time.perf_counter()
        predictor.read_once(previous, encoded)
        spent["regression"] = (time.perf_counter() - mid) * 1e3
        spent["total"] = (time.perf_counter() - start) * 1e3
        readings.append(dict(spent))
    readings = readings[1:]  # the first warms up

    def ms(name):
        return statistics.median(r.get(name, 0.0) for r in readings)

    total = ms("total")
    convolutions = sum(ms(label) for label, _ in layers) - ms("kernel maps")
    stages = [
        ("voxelisation (normals, voxel means)", ms("voxelisation")),
        ("kernel maps", ms("kernel maps")),
        ("sparse convolutions", convolutions),
        ("BEV projection", ms("BEV projection")),
        (
            "rest of the encoder (norms, ReLUs, casts)",
            ms("encoder") - convolutions - ms("kernel maps") - ms("BEV projection"),
        ),
        ("regression (trunk, flow heads, fit)", ms("regression")),
        ("total", total),
    ]
    stage_table = [[name, value, f"{100 * value / total:.0f} %"] for name, value in stages]
    layer_table = [[label, ms(label)] for label, _ in layers]
    return stage_table, layer_table, voxels.coords.shape[0]


def training_ms(root: Path, name: str, threads: int, repeats: int) -> float:
    """ms of one training step of config `name`: forward and backward of pair 10 -> 11."""
    import torch
    from bench_model import paper_loss

    from selfvoxelo.config import load_config
    from selfvoxelo.datasets import open_dataset
    from selfvoxelo.losses import SelfSupervisedLoss
    from selfvoxelo.model import build_model
    from selfvoxelo.preprocess import voxelize_sweeps

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    config = load_config(name)
    net = build_model(config).train()
    seq = open_dataset(root, "00")
    prev, curr = (voxelize_sweeps([seq[i]], config.preprocess) for i in (10, 11))
    objective = SelfSupervisedLoss(config.loss)

    def step():
        net.zero_grad(set_to_none=True)
        paper_loss(objective, prev, curr, net(prev, curr)).backward()

    return median_ms(step, repeats)[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=5, help="timings of each stage and training step")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:  # a training step in a process of its own, as a run has
        print(json.dumps(training_ms(Path(args.child[0]), args.child[1], args.threads, args.repeats)))
        return
    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        root = work / "town"
        simulate = [*EXE, "simulate", str(root), "--frames", str(args.frames), "--seed", "12", "--profile", "urban"]
        subprocess.run(simulate, check=True, capture_output=True)
        rows = methods_table(root, work, args.frames, args.rounds, args.threads)
        for name in ("small", "paper"):
            child = [sys.executable, __file__, "--child", str(root), name, "--threads", str(args.threads)]
            child += ["--repeats", str(args.repeats)]
            done = subprocess.run(child, check=True, capture_output=True, text=True)
            step = json.loads(done.stdout.strip().splitlines()[-1])
            rows.append([f"training step, {name}", step, "", "", f"<= {TRAINING_TARGET_MS[name]:g} ms", ""])
        stages, layers, voxels = stage_rows(root, args.threads, args.repeats)
    print_table(
        f"ms a frame on a simulated urban town, {args.frames} frames, median of {args.rounds} rounds; "
        f"{args.threads} threads",
        ["run", "ms", "x KISS-ICP", "rounds' range", "target", "peak RSS MiB"],
        rows,
    )
    print_table(
        f"one plain reading of the shipped net by stage, frame 10 -> 11 ({voxels} voxels)",
        ["stage", "ms", "share"],
        stages,
    )
    print_table("the encoder by layer (each layer's kernel map included)", ["layer", "ms"], layers)


if __name__ == "__main__":
    main()
