"""Training benchmark: simulate five towns, train the `small` config on three of them
for a fixed time on this machine, run it as odometry on the fourth, and print its KITTI t_rel /
r_rel beside constant velocity and scan-to-scan point-to-point ICP (identity initial guess, the
paper's baseline) on the same sequence. No ground truth is read in training, and none is used to
pick the checkpoint: validation every 200 steps on a fifth town, 04 (400 frames, held out from both),
estimates the net's drift from point-to-plane ICP's corrections of its motions
(`train.validation_score: icp_drift`), and both that best.pt and the last checkpoint are scored on
town 03.

    python benchmarks/bench_training.py [--data DIR] [--out DIR] [--minutes 30]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from harness import REPO, machine_line

from selfvoxelo.evaluation.report import format_figure
from selfvoxelo.model.checkpoint import load_checkpoint

TOWNS = {"00": "urban", "01": "suburban", "02": "mixed", "03": "urban", "04": "urban"}  # 00-02 train, 03 test
VALIDATION, VALIDATION_FRAMES = "04", 400
SEED, FRAMES = 100, 1000


def selfvoxelo(*args: str) -> None:
    print("$ selfvoxelo " + " ".join(args), flush=True)
    subprocess.run([sys.executable, "-m", "selfvoxelo", *args], check=True)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", type=Path, default=REPO / "results" / "bench_training" / "data")
    parser.add_argument("--out", type=Path, default=REPO / "results" / "bench_training")
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--config", default="small")
    args = parser.parse_args()
    for seq, profile in TOWNS.items():
        if not (args.data / "sequences" / seq / "velodyne").is_dir():
            frames = VALIDATION_FRAMES if seq == VALIDATION else FRAMES
            selfvoxelo(
                "simulate",
                str(args.data),
                "--sequences",
                seq,
                "--frames",
                str(frames),
                "--seed",
                str(SEED),
                "--profile",
                profile,
            )
    run = args.out / "run"
    config = args.out / "config.yaml"  # the named config, validated without ground truth
    args.out.mkdir(parents=True, exist_ok=True)
    config.write_text(
        f"base: {args.config}\ntrain:\n  validation_score: icp_drift\n  validate_every: 200\n"
        f"  validation_frames: {VALIDATION_FRAMES}\n"
    )
    start = time.perf_counter()
    if not (run / "checkpoints" / "last.pt").is_file():
        selfvoxelo(
            "train",
            "--config",
            str(config),
            "--data",
            str(args.data),
            "--sequences",
            "00",
            "01",
            "02",
            "--val-sequence",
            VALIDATION,
            "--out",
            str(run),
            "--minutes",
            str(args.minutes),
            "--quiet",
        )
    wall = (time.perf_counter() - start) / 60
    checkpoints = run / "checkpoints"
    selfvoxelo(
        "benchmark",
        "--data",
        str(args.data),
        "--sequences",
        "03",
        "--methods",
        "net",
        "zero-motion",
        "icp-po2po",
        "--checkpoint",
        str(checkpoints / "last.pt"),
        "--out",
        str(args.out / "eval"),
        "--quiet",
    )
    selfvoxelo(
        "benchmark",
        "--data",
        str(args.data),
        "--sequences",
        "03",
        "--methods",
        "net",
        "--checkpoint",
        str(checkpoints / "best.pt"),
        "--out",
        str(args.out / "eval_best"),
        "--quiet",
    )
    results = json.loads((args.out / "eval" / "results.json").read_text())
    best = json.loads((args.out / "eval_best" / "results.json").read_text())["net"]
    chosen = load_checkpoint(checkpoints / "best.pt", "cpu")["training"]
    steps = sum(1 for _ in open(run / "log.csv")) - 1
    print(
        f"\nTraining benchmark ({machine_line()}): `{args.config}` trained {steps} steps in {wall:.1f} min "
        f"(budget {args.minutes:g} min) on simulated towns 00-02, scored on town 03 ({FRAMES} frames)"
    )
    print("| method | t_rel % | r_rel deg/100m | segments |\n|---|---|---|---|")
    rows = {
        f"net, best.pt (step {chosen['step']}, the lowest drift ICP estimates on town {VALIDATION})": best,
        f"net, last.pt (step {steps})": results.pop("net"),
        **results,
    }
    for method, r in rows.items():
        m = r["sequences"]["03"]
        print(f"| {method} | {format_figure(m['t_rel'], 2)} | {format_figure(m['r_rel'], 2)} | {m['segments']} |")


if __name__ == "__main__":
    main()
