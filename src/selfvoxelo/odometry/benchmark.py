"""The benchmark: every method on every sequence, with the paper's Table 1 (t_rel / r_rel per
sequence and their mean), a runtime table, results.json and plots.

Layout of OUT: `table.md`, `results.json`, `config.yaml` (every method's options as run: a valid
`--method-config`), `plots/trajectories_NN.png`, `plots/errors_by_length.png`, and one results
folder per method and sequence, `runs/<method>/<NN>/` (as `selfvoxelo odometry`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from .. import atomic
from ..datasets import open_dataset
from ..evaluation import SEGMENT_LENGTHS
from ..evaluation.plots import LIDAR_PLANE, plot_errors_by_length, plot_trajectories
from ..evaluation.report import format_figure, no_segment_note
from ..threads import ThreadPolicy
from .method import Runtime, make_method
from .pipeline import OdometryPipeline, parse_frames
from .results import file_stem, write_results
from .results import timing as timing_json
from .timing import STAGES


@dataclass
class MethodRuns:
    metrics: dict = field(default_factory=dict)  # sequence -> metrics of that sequence
    timing: dict = field(default_factory=dict)  # sequence -> timing.json


def run_benchmark(
    data: str | Path,
    sequences: list[str | None],
    methods: list[str],
    out: str | Path,
    method_options: dict[str, dict] | None = None,
    frames: str | None = None,
    runtime: Runtime | None = None,
    progress: bool = True,
    vertical_correction_deg: float = 0.0,
    thread_policy: ThreadPolicy | None = None,
    split: PaperSplit | None = None,
) -> dict:
    """Run every method on every sequence; `method_options` maps a method to its options. The
    sweeps are read with the KITTI loader's `vertical_correction_deg`; `thread_policy` follows the
    load; with `split`, table.md is in the paper's layout."""
    out = Path(out)
    runtime = runtime or Runtime()
    device, threads = runtime.device, runtime.threads
    method_options = method_options or {}
    runs = {m: MethodRuns() for m in methods}
    resolved = {}
    opened = [open_dataset(data, name, vertical_correction_deg=vertical_correction_deg) for name in sequences]
    spans = [parse_frames(frames, len(seq), f"sequence {seq.name}") for seq in opened]  # every fault first
    for seq, span in zip(opened, spans):
        trajectories, gt = {}, None
        for method in methods:
            runner = make_method(method, method_options.get(method), runtime)
            resolved[method] = runner.resolved_options()
            result = OdometryPipeline(seq, runner, span, progress=progress, thread_policy=thread_policy).run()
            folder = out / "runs" / method / file_stem(seq.name)
            metrics = write_results(folder, result, {"data": str(data)}, device=device, threads=threads)
            runs[method].timing[seq.name] = timing_json(result, device, threads)
            if metrics is not None:
                runs[method].metrics[seq.name] = metrics["sequences"][seq.name]
            trajectories[method] = result.poses
            gt = result.ground_truth
        plot_trajectories(
            out / "plots" / f"trajectories_{file_stem(seq.name)}.png",
            gt,
            trajectories,
            title=f"sequence {seq.name} (LiDAR frame, top view)",
            plane=LIDAR_PLANE,
        )
    atomic.write_text(out / "config.yaml", yaml.safe_dump({"data": str(data), "methods": resolved}, sort_keys=False))
    results = {m: _method_json(r) for m, r in runs.items()}
    atomic.write_json(out / "results.json", results)
    by_length = {m: r["all"].get("by_length", {}) for m, r in results.items() if r["all"]["segments"]}
    if by_length:
        plot_errors_by_length(
            out / "plots" / "errors_by_length.png", by_length, title="error against segment length, all sequences"
        )
    atomic.write_text(out / "table.md", format_benchmark(results, [s for s in runs[methods[0]].timing], split))
    return results


def pool_segments(figures: list[dict]) -> dict:
    """t_rel and r_rel of several scored runs pooled as the devkit pools sequences (each segment
    counts once), with their segments; NaN figures where none has a segment."""
    scored = [f for f in figures if f["segments"]]
    total = sum(f["segments"] for f in scored)
    if not total:
        return {"t_rel": float("nan"), "r_rel": float("nan"), "segments": 0}
    pooled = {k: sum(f[k] * f["segments"] for f in scored) / total for k in ("t_rel", "r_rel")}
    return {**pooled, "segments": total}


def frames_weighted(timings: list[dict], key: str, stage: str | None = None) -> float:
    """A timing.json figure (or one stage of `ms_per_frame`) over several runs, weighted by frames."""
    values = [t[key] if stage is None else t[key].get(stage, 0.0) for t in timings]
    return float(np.average(values, weights=[t["frames"] for t in timings]))


def _method_json(runs: MethodRuns) -> dict:
    """Per method: the metrics JSON (docs/file_formats.md) (sequences + pooled `all`) plus timing."""
    seqs = runs.metrics
    pooled = pool_segments(list(seqs.values()))
    if pooled["segments"]:
        pooled["by_length"] = {}
        for L in SEGMENT_LENGTHS:
            key = f"{int(L)}"
            by_length = pool_segments([m["by_length"][key] for m in seqs.values() if key in m.get("by_length", {})])
            if by_length["segments"]:
                pooled["by_length"][key] = by_length
    return {"sequences": seqs, "all": pooled, "timing": runs.timing}


def _trajectory_errors(results: dict, sequences: list[str]) -> list[str]:
    """Markdown lines: ATE and RPE of every method and sequence, which exist for any path length."""
    if not any(results[m]["sequences"] for m in results):
        return []
    lines = ["## Trajectory errors (ATE m after SE(3) alignment, RPE m per frame)", ""]
    lines += ["| method | " + " | ".join(f"{s} ATE | {s} RPE" for s in sequences) + " |"]
    lines += ["|" + "---|" * (2 * len(sequences) + 1)]
    for method, r in results.items():
        cells = []
        for s in sequences:
            m = r["sequences"].get(s, {})
            cells += [format_figure(m.get("ate"), 3), format_figure(m.get("rpe_m"), 4)]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    first = next(r["sequences"] for r in results.values() if r["sequences"])
    note = no_segment_note(first)
    return lines + (["", note] if note else []) + [""]


@dataclass(frozen=True)
class PaperSplit:
    """The split of the paper's Table 1: the training sequences' mean, each test sequence, and the
    test sequences' mean (KITTI: 00-06 and 07-10)."""

    train: tuple[str, ...] = ("00", "01", "02", "03", "04", "05", "06")
    test: tuple[str, ...] = ("07", "08", "09", "10")

    @property
    def sequences(self) -> list[str]:
        return [*self.train, *(s for s in self.test if s not in self.train)]


def span_label(names: tuple[str, ...]) -> str:
    """`00-06` for a run of consecutive sequence numbers, else the names joined by commas."""
    numbers = [int(n) for n in names] if all(n.isdigit() for n in names) else []
    if len(names) > 1 and numbers == list(range(numbers[0], numbers[0] + len(numbers))):
        return f"{names[0]}-{names[-1]}"
    return ",".join(names)


def _figures(r: dict, sequence: str) -> tuple[float | None, float | None]:
    m = r["sequences"].get(sequence)
    return (m["t_rel"], m["r_rel"]) if m and m["segments"] else (None, None)


def _mean_figures(r: dict, sequences) -> tuple[str, str]:
    """The mean of the sequences' t_rel and r_rel, as the paper's table (over those with a segment)."""
    scored = [f for f in (_figures(r, s) for s in sequences) if f[0] is not None]
    if not scored:
        return "-", "-"
    return format_figure(np.mean([t for t, _ in scored]), 2), format_figure(np.mean([q for _, q in scored]), 2)


def _accuracy(results: dict, sequences: list[str]) -> list[str]:
    lines = ["## Accuracy (KITTI metric: t_rel %, r_rel deg/100 m over 100-800 m segments)", ""]
    header = "| method | " + " | ".join(f"{s} t_rel | {s} r_rel" for s in sequences) + " | avg t_rel | avg r_rel |"
    lines += [header, "|" + "---|" * (2 * len(sequences) + 3)]
    for method, r in results.items():
        cells = [format_figure(v, 2) for s in sequences for v in _figures(r, s)]
        lines.append(f"| {method} | " + " | ".join(cells + list(_mean_figures(r, sequences))) + " |")
    return lines + [
        "",
        "avg: mean of the sequences' figures, as the paper's table; "
        "results.json `all` pools every segment (devkit stats.txt).",
        "",
    ]


def _paper_accuracy(results: dict, split: PaperSplit) -> list[str]:
    """The columns of the paper's Table 1: training mean, each test sequence, test mean."""
    train, test = span_label(split.train), span_label(split.test)
    lines = ["## Accuracy in the paper's layout (t_rel %, r_rel deg/100 m over 100-800 m segments)", ""]
    names = [f"{train} (train)", *split.test, f"{test} (test)"]
    lines += ["| method | " + " | ".join(f"{n} t_rel | {n} r_rel" for n in names) + " |"]
    lines += ["|" + "---|" * (2 * len(names) + 1)]
    for method, r in results.items():
        cells = list(_mean_figures(r, split.train))
        cells += [format_figure(v, 2) for s in split.test for v in _figures(r, s)]
        cells += list(_mean_figures(r, split.test))
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return lines + [
        "",
        f"{train} and {test}: means of the sequences' figures, as the paper's Table 1; the network was "
        f"trained on {train} only if the checkpoint says so (`selfvoxelo checkpoint show`).",
        "",
    ]


def format_benchmark(results: dict, sequences: list[str], split: PaperSplit | None = None) -> str:
    """Markdown: the accuracy table (per sequence, or in the paper's layout where `split` is given),
    trajectory errors, then the runtime table."""
    lines = _paper_accuracy(results, split) if split else _accuracy(results, sequences)
    lines += _trajectory_errors(results, sequences)
    lines += ["## Runtime per frame (ms; median of the per-frame totals, mean of each stage)", ""]
    lines += [
        "| method | points/sweep | total (median) | deskew | voxelize | features | regression | registration "
        "| mapping | frames/s | fallbacks |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    all_timings = [t for r in results.values() for t in r["timing"].values()]
    for method, r in results.items():
        timings = list(r["timing"].values())
        median = frames_weighted(timings, "median_total_ms")
        stages = [frames_weighted(timings, "ms_per_frame", s) for s in STAGES]
        fallbacks = sum(len(t["fallback_frames"]) for t in timings)
        lines.append(
            f"| {method} | {frames_weighted(timings, 'points_per_sweep'):.0f} | {median:.1f} | "
            + " | ".join(f"{v:.1f}" for v in stages)
            + f" | {1000.0 / median if median > 0 else float('inf'):.1f} | {fallbacks} |"
        )
    device, threads = all_timings[0]["device"], all_timings[0]["threads"]
    lines += ["", f"device: {device}, threads: {threads}; per-sequence medians are averaged weighted by frames.", ""]
    return "\n".join(lines)
