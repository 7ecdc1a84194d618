"""Shared benchmark plumbing: median wall time of repeated runs, peak memory while running, and a
plain-text table. Benchmarks print; they never assert on time."""

from __future__ import annotations

import os
import statistics
import threading
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("SELFVOXELO_SHARED_DATA", REPO.parent / "shared" / "data"))


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _high_water_bytes() -> int | None:
    """The kernel's peak resident set (VmHWM) of this process, or None where there is none."""
    try:
        with open("/proc/self/status") as f:
            return next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmHWM:"))
    except (OSError, StopIteration):
        return None


def _reset_high_water() -> bool:
    """Lower VmHWM to the current RSS (Linux >= 4.0: write 5 to /proc/self/clear_refs)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return _high_water_bytes() is not None
    except OSError:
        return False


class PeakMemory:
    """Peak resident memory above the starting level while the block runs, so allocations of C++
    libraries count too; on CUDA, also torch's peak allocated memory.

    On Linux the kernel keeps the peak (VmHWM, reset on entry), at no cost to the block. Elsewhere a
    thread samples the RSS every ms; that thread takes the GIL and a core, which slows what is
    being timed on 2 cores (docs/findings.md), hence the kernel's figure first.
    """

    def __init__(self, cuda: bool = False):
        self.cuda = cuda
        self.peak_mb = 0.0
        self.cuda_peak_mb = 0.0

    def __enter__(self):
        self._start = _rss_bytes()
        self._peak = self._start
        self._kernel = _reset_high_water()
        if not self._kernel:
            self._stop = threading.Event()
            self._thread = threading.Thread(target=self._sample, daemon=True)
            self._thread.start()
        if self.cuda:
            import torch

            torch.cuda.reset_peak_memory_stats()
        return self

    def _sample(self):
        while not self._stop.is_set():
            self._peak = max(self._peak, _rss_bytes())
            time.sleep(0.001)

    def __exit__(self, *exc):
        if self._kernel:
            self._peak = max(self._peak, _high_water_bytes())
        else:
            self._stop.set()
            self._thread.join()
        self._peak = max(self._peak, _rss_bytes())
        self.peak_mb = (self._peak - self._start) / 2**20
        if self.cuda:
            import torch

            self.cuda_peak_mb = torch.cuda.max_memory_allocated() / 2**20
        return False


def median_ms(
    fn: Callable[[], object], repeats: int = 5, warmup: int = 1, sync: Callable[[], None] | None = None
) -> tuple[float, list[float]]:
    """Median and all wall times in ms of `fn()` over `repeats` runs after `warmup` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        if sync:
            sync()
        start = time.perf_counter()
        fn()
        if sync:
            sync()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times), times


def interleaved_median_ms(fns: list[Callable[[], object]], repeats: int = 5, warmup: int = 1) -> list[float]:
    """Median wall time in ms of each of `fns`, run in turn within every repeat: this machine's
    speed drifts by the minute, and one run after another would lay the drift on the comparison."""
    for _ in range(warmup):
        for fn in fns:
            fn()
    times = [[] for _ in fns]
    for _ in range(repeats):
        for fn, own in zip(fns, times):
            start = time.perf_counter()
            fn()
            own.append((time.perf_counter() - start) * 1e3)
    return [statistics.median(own) for own in times]


def print_table(title: str, columns: list[str], rows: list[list]) -> str:
    """Print (and return) a fixed-width table; floats get 1-3 significant decimals."""

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}" if abs(v) < 1e5 else f"{v:.3g}"
        return str(v)

    cells = [[fmt(v) for v in row] for row in rows]
    widths = [max(len(c), *(len(r[k]) for r in cells)) for k, c in enumerate(columns)]
    line = "  ".join(c.rjust(w) for c, w in zip(columns, widths))
    out = [title, line, "-" * len(line)] + ["  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in cells]
    text = "\n".join(out)
    print(text + "\n", flush=True)
    return text


def machine_line() -> str:
    import platform

    import torch

    cpu = platform.processor() or platform.machine()
    return f"{cpu}, {os.cpu_count()} cores, torch {torch.__version__}, {torch.get_num_threads()} threads"


def parse_args(doc: str | None, repeats: int, device: bool = True, extra: Callable | None = None):
    """The options every benchmark takes (--threads, --repeats, and --device where it runs torch
    models); `extra(parser)` adds a script's own. Sets torch's thread count."""
    import argparse

    import torch

    parser = argparse.ArgumentParser(description=(doc or "").splitlines()[0] if doc else None)
    parser.add_argument("--threads", type=int, default=2)
    if device:
        parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=repeats)
    if extra:
        extra(parser)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    return args


def kitti_sweeps() -> Path:
    """The real KITTI sample in ../shared/data, or where it is absent its simulated stand-in
    (sequences 07 and 00 alike, made once under results/benchmark_sample), having said which."""
    root = SHARED_DATA / "kitti_sweeps"
    if root.is_dir():
        print(f"sweeps: the real KITTI sample, {root}")
        return root
    from selfvoxelo.simulation.sample import simulated_sample

    sample = simulated_sample(REPO / "results" / "benchmark_sample")
    print(f"sweeps: the simulated stand-in for the real KITTI sample ({root} not found), {sample}")
    return sample
