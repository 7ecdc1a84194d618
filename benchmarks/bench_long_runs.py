"""Memory over long runs: the resident memory of a long `odometry` run at frame 500 and at its end,
and of a long `train` run at each tenth of its minutes and at its end. Flat memory keeps the two within
10 %; a leak (a map, a cache or a log that grows each frame) shows as a ratio above 1.1.

    python benchmarks/bench_long_runs.py [--frames 4000] [--methods cv+mapping kiss-icp net]
                                         [--train-minutes 30]

The sweeps are simulated (an urban town, seed 12) once, into a temporary folder; each method runs
in its own process, so that one's memory does not count for the next.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from harness import machine_line, print_table

EXE = [sys.executable, "-m", "selfvoxelo"]


def resident_mb() -> tuple[float, float]:
    """(resident, peak resident) memory of this process in MiB."""
    fields = {}
    with open("/proc/self/status") as f:
        for line in f:
            key, _, value = line.partition(":")
            fields[key] = value
    return int(fields["VmRSS"].split()[0]) / 1024, int(fields["VmHWM"].split()[0]) / 1024


def odometry_child(root: str, method: str, frames: int, mark: int) -> None:
    """Runs in a child: the method over `frames` sweeps; prints the memory at `mark` and at the end."""
    from selfvoxelo.datasets import open_dataset
    from selfvoxelo.odometry import OdometryPipeline, make_method

    seq = open_dataset(root, "00")
    seen = {}

    class Watched:  # the sequence, noting the memory when frame `mark` is read
        name, poses, timestamps, lidar_to_camera, raw_sweeps = (
            seq.name,
            seq.poses,
            seq.timestamps,
            seq.lidar_to_camera,
            seq.raw_sweeps,
        )

        def __len__(self):
            return len(seq)

        def __getitem__(self, i):
            if i == mark:
                seen["mark"] = resident_mb()
            return seq[i]

    OdometryPipeline(Watched(), make_method(method), range(frames), progress=False).run()
    print(json.dumps({"mark": seen["mark"], "end": resident_mb()}))


def train_child(root: str, out: str, minutes: float) -> None:
    """Runs in a child: `small` for `minutes`, its threads following the load as `train`'s do;
    prints the memory at each tenth of the minutes and at the end."""
    from selfvoxelo.cli import default_threads
    from selfvoxelo.config import load_config
    from selfvoxelo.threads import choose_threads
    from selfvoxelo.training import Trainer
    from selfvoxelo.training import trainer as trainer_module

    tenths = []
    report = trainer_module.Trainer._report

    def watched(self, losses, state, *rest):
        report(self, losses, state, *rest)
        if state["elapsed_s"] >= 6 * minutes * (len(tenths) + 1):
            tenths.append(resident_mb() + (state["step"], state["elapsed_s"] / 60))

    trainer_module.Trainer._report = watched
    policy = choose_threads(None, default_threads())
    config = load_config("small")  # its 3000 steps would end the run in an hour: the minutes decide
    config = config.model_copy(update={"train": config.train.model_copy(update={"max_steps": 10**7})})
    trainer = Trainer(config, root, ["00"], out, minutes=minutes, progress=False, thread_policy=policy)
    summary = trainer.run()
    print(json.dumps({"tenths": tenths, "end": resident_mb() + (summary.steps, minutes)}))


def child(args: list[str]) -> dict:
    done = subprocess.run([sys.executable, __file__, *args], check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=4000)
    parser.add_argument("--mark", type=int, default=500)
    parser.add_argument("--methods", nargs="*", default=["cv+mapping", "kiss-icp"])
    parser.add_argument("--train-minutes", type=float, default=0.0, help="0: no training run")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        kind, *rest = args.child
        if kind == "odometry":
            odometry_child(rest[0], rest[1], int(rest[2]), int(rest[3]))
        else:
            train_child(rest[0], rest[1], float(rest[2]))
        return
    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "town"
        subprocess.run(
            [*EXE, "simulate", str(root), "--frames", str(args.frames), "--seed", "12", "--profile", "urban"],
            check=True,
            capture_output=True,
        )
        rows = []
        for method in args.methods:
            seen = child(["--child", "odometry", str(root), method, str(args.frames), str(args.mark)])
            (rss_mark, peak_mark), (rss_end, peak_end) = seen["mark"], seen["end"]
            rows.append([f"odometry {method}", f"frame {args.mark}", rss_mark, peak_mark, f"frame {args.frames}"])
            rows[-1] += [rss_end, peak_end, peak_end / peak_mark]
            print(rows[-1], flush=True)
        if args.train_minutes:
            seen = child(["--child", "train", str(root), str(Path(tmp) / "run"), str(args.train_minutes)])
            (rss_mark, peak_mark, step_mark, _), (rss_end, peak_end, step_end, _) = seen["tenths"][0], seen["end"]
            rows.append(["train small", f"step {step_mark}", rss_mark, peak_mark, f"step {step_end}"])
            rows[-1] += [rss_end, peak_end, peak_end / peak_mark]
            print_table(
                "training memory at each tenth of its minutes (MiB)",
                ["minute", "step", "RSS", "peak RSS", "peak / first tenth's"],
                [[round(m, 1), step, rss, peak, peak / peak_mark] for rss, peak, step, m in seen["tenths"]]
                + [["end", step_end, rss_end, peak_end, peak_end / peak_mark]],
            )
    print_table(
        "resident memory of long runs (MiB)",
        ["run", "at", "RSS", "peak RSS", "then at", "RSS", "peak RSS", "peak ratio"],
        rows,
    )


if __name__ == "__main__":
    main()
