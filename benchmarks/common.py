"""Shared helpers of the benchmarks: timing, peak memory, tables, the real KITTI sweeps."""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path
from typing import Callable

import torch

REPO = Path(__file__).resolve().parents[1]
DEFAULT_SWEEPS = Path(os.environ.get("SELFVOXELO_SHARED_DATA", REPO.parent / "shared" / "data")) / "kitti_sweeps"


def synchronize(device: torch.device | str) -> None:
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()


def median_ms(fn: Callable[[], object], repeats: int = 5, warmup: int = 1, device="cpu") -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        synchronize(device)
        start = time.perf_counter()
        fn()
        synchronize(device)
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def reset_peak_memory(device="cpu") -> None:
    """Start a new peak: CUDA's allocator counter, or the process's RSS high-water mark (Linux)."""
    if torch.device(device).type == "cuda":
        torch.cuda.reset_peak_memory_stats()
        return
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def peak_memory_mb(device="cpu") -> float:
    """Since the reset: peak CUDA memory allocated, or on CPU the process's peak resident memory
    (VmHWM; it includes the interpreter and torch, about 250 MB, and memory the allocator kept)."""
    if torch.device(device).type == "cuda":
        return torch.cuda.max_memory_allocated() / 2**20
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def memory_label(device) -> str:
    return "peak CUDA MB" if torch.device(device).type == "cuda" else "peak RSS MB"


def print_table(headers: list[str], rows: list[list]) -> None:
    cells = [[f"{c:.1f}" if isinstance(c, float) else str(c) for c in row] for row in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) for i, h in enumerate(headers)]
    print("| " + " | ".join(h.ljust(w) for h, w in zip(headers, widths)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for row in cells:
        print("| " + " | ".join(c.ljust(w) for c, w in zip(row, widths)) + " |")


def describe_machine(device) -> str:
    threads = torch.get_num_threads()
    name = torch.cuda.get_device_name() if torch.device(device).type == "cuda" else f"CPU, {threads} threads"
    return f"torch {torch.__version__}, {name}"
