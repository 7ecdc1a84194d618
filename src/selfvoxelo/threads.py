"""CPU threads that follow the machine's load.

Torch's OpenMP threads spin while they wait for each other: the fastest way on an idle machine, and
a trap on a busy one. A thread whose core another program holds waits for the scheduler, and every
parallel step waits for that thread, so one busy core made the network 3.5 times slower on 2 cores
(docs/results.md, "Under load"). `ThreadGovernor` reads every few seconds how many cores other
programs keep busy and gives torch the rest, up to the count asked for.
"""

from __future__ import annotations

import os
import time

import torch

from .errors import log

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def _machine_busy_ticks() -> int:
    """Ticks the cores this process may run on spent busy (not idle, not waiting for a disk) since
    boot; other cores of the host, which a container's /proc/stat may list, do not count."""
    ours = _affinity()
    busy = 0
    with open("/proc/stat") as f:
        for line in f:
            name, *values = line.split()
            if not (name.startswith("cpu") and name[3:].isdigit()):
                continue
            if ours is None or int(name[3:]) in ours:
                fields = [int(v) for v in values]
                busy += sum(fields) - fields[3] - fields[4]
    return busy


def _process_ticks(pid: str) -> int:
    """Ticks process `pid` (all its threads) spent on a core; 0 for one that has ended."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rpartition(")")[2].split()
    except OSError:
        return 0
    return int(fields[11]) + int(fields[12])  # utime, stime


def _own_ticks() -> int:
    """Ticks this process and its live children (a DataLoader's workers) spent on a core."""
    children = []
    for task in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{task}/children") as f:
                children += f.read().split()
        except OSError:
            pass
    return _process_ticks("self") + sum(_process_ticks(pid) for pid in children)


def _affinity() -> set[int] | None:
    try:
        return os.sched_getaffinity(0)
    except AttributeError:  # not Linux
        return None


def usable_cores() -> int:
    ours = _affinity()
    return len(ours) if ours is not None else os.cpu_count() or 1


class ThreadGovernor:
    """Keeps torch at the threads the machine has free, between 1 and `most`, measured over the last
    `period_s` seconds. Where /proc cannot be read (not Linux) it keeps `most`."""

    def __init__(self, most: int, period_s: float = 2.0, first_s: float = 0.5):
        self.most = max(1, most)
        self.period_s = period_s
        self._wait = first_s  # the first reading comes sooner: a machine busy at the start
        self.cores = usable_cores()
        self.threads = self.most
        self.lowest = self.most
        torch.set_num_threads(self.most)
        try:
            self._last = (time.monotonic(), _machine_busy_ticks(), _own_ticks())
        except (OSError, ValueError, IndexError):
            self._last = None

    def others_busy(self, now: float) -> float | None:
        """Cores other programs kept busy since the last reading (None before `period_s` has gone)."""
        then, busy_then, own_then = self._last
        if now - then < self._wait:
            return None
        busy, own = _machine_busy_ticks(), _own_ticks()
        self._last, self._wait = (now, busy, own), self.period_s
        return max(0.0, (busy - busy_then) - (own - own_then)) / CLOCK_TICKS / (now - then)

    def poll(self) -> int:
        """The thread count for the next piece of work, changed only every `period_s`."""
        if self._last is None:
            return self.threads
        others = self.others_busy(time.monotonic())
        if others is None:
            return self.threads
        threads = max(1, min(self.most, int(self.cores - others + 0.5)))
        if threads != self.threads:
            if threads < self.lowest:
                log.info(
                    "other programs keep %.1f of %d cores busy: torch runs on %d thread(s) while they do "
                    "(--threads N fixes the count)",
                    others,
                    self.cores,
                    threads,
                )
                self.lowest = threads
            torch.set_num_threads(threads)
            self.threads = threads
        return self.threads


class FixedThreads:
    """The thread count the user asked for, kept whatever the load."""

    def __init__(self, threads: int):
        self.threads = max(1, threads)
        torch.set_num_threads(self.threads)

    def poll(self) -> int:
        return self.threads


ThreadPolicy = ThreadGovernor | FixedThreads


def choose_threads(threads: int | None, most: int) -> ThreadPolicy:
    """`--threads N` fixes N; left out, a governor follows the load up to `most`."""
    return FixedThreads(threads) if threads is not None else ThreadGovernor(most)
