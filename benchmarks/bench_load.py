"""The network under load: `selfvoxelo odometry --method net` on a simulated town, ms a frame
(median of the frames) on an idle machine, with one core kept busy by another program, and beside
a second process running the same command. Each row is a thread setting and OpenMP wait policy;
the ratio is against the same setting on the idle machine. A busy core takes half of 2 cores, so
a run that stays within about 2x of its idle speed loses only that share.

    python benchmarks/bench_load.py [--frames 12] [--settings 2:ACTIVE 2:PASSIVE 1:ACTIVE default]

A setting is THREADS:POLICY, with `-` leaving OMP_WAIT_POLICY unset, or `default`: no --threads and no
OMP_WAIT_POLICY, what a user gets.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness import machine_line, print_table

EXE = [sys.executable, "-m", "selfvoxelo"]
CONDITIONS = ("idle", "one busy core", "beside a second run")


def simulate(root: Path, frames: int) -> None:
    subprocess.run(
        [*EXE, "simulate", str(root), "--frames", str(frames), "--seed", "11", "--profile", "urban"],
        check=True,
        capture_output=True,
    )


def command(root: Path, out: Path, frames: int, setting: str) -> tuple[list[str], dict]:
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    args = [*EXE, "odometry", "--data", str(root), "--sequence", "00", "--method", "net"]
    args += ["--frames", f"0:{frames}", "--out", str(out), "--quiet", "--overwrite"]
    if setting != "default":
        threads, policy = setting.split(":")
        args += ["--threads", threads]
        if policy != "-":
            env["OMP_WAIT_POLICY"] = policy
    return args, env


def ms_per_frame(out: Path) -> float:
    return json.loads((out / "timing.json").read_text())["median_total_ms"]


def run_under(condition: str, root: Path, work: Path, frames: int, setting: str) -> float:
    """ms a frame of one run under `condition`; whatever loads the machine is stopped afterwards."""
    args, env = command(root, work / "run", frames, setting)
    load = None
    if condition == "one busy core":
        load = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    elif condition == "beside a second run":
        sweeps = len(os.listdir(root / "sequences" / "00" / "velodyne"))
        other, other_env = command(root, work / "other", sweeps, setting)
        load = subprocess.Popen(other, env=other_env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(8)  # past its start-up: the model loaded and frames running
    try:
        subprocess.run(args, env=env, check=True, capture_output=True)
    finally:
        if load is not None:
            load.kill()
            load.wait()
    return ms_per_frame(work / "run")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=12)
    parser.add_argument("--settings", nargs="+", default=["2:-", "2:PASSIVE", "1:-", "default"])
    args = parser.parse_args()
    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        root = work / "town"
        simulate(root, 4 * args.frames)  # the second run goes on for longer than the timed one
        rows = []
        for setting in args.settings:
            times = [run_under(condition, root, work, args.frames, setting) for condition in CONDITIONS]
            rows.append([setting, *times, *(t / times[0] for t in times[1:])])
            print(f"{setting}: " + ", ".join(f"{t:.0f} ms" for t in times), flush=True)
    print_table(
        f"net on a simulated town, {args.frames} frames (ms a frame, median; ratio to idle)",
        ["threads:policy", *CONDITIONS, "busy / idle", "second / idle"],
        rows,
    )


if __name__ == "__main__":
    main()
