"""The thread governor gives torch the cores other programs leave free, and a fixed count stays."""

import torch

from selfvoxelo import threads as threads_module
from selfvoxelo.threads import FixedThreads, ThreadGovernor


class Clock:
    """A machine whose busy ticks and own ticks the test sets, CLOCK_TICKS a second."""

    def __init__(self, monkeypatch):
        self.now, self.busy, self.own = 0.0, 0, 0
        monkeypatch.setattr(threads_module.time, "monotonic", lambda: self.now)
        monkeypatch.setattr(threads_module, "_machine_busy_ticks", lambda: self.busy)
        monkeypatch.setattr(threads_module, "_own_ticks", lambda: self.own)
        monkeypatch.setattr(threads_module, "usable_cores", lambda: 2)

    def run(self, seconds, own_cores, other_cores):
        ticks = threads_module.CLOCK_TICKS * seconds
        self.now += seconds
        self.own += round(own_cores * ticks)
        self.busy += round((own_cores + other_cores) * ticks)


def test_the_governor_follows_what_other_programs_take(monkeypatch, caplog):
    before = torch.get_num_threads()
    try:
        clock = Clock(monkeypatch)
        governor = ThreadGovernor(2, period_s=2.0, first_s=0.5)
        assert governor.poll() == 2 and torch.get_num_threads() == 2
        clock.run(0.5, own_cores=1.0, other_cores=1.0)  # another program holds a core
        with caplog.at_level("INFO", logger="selfvoxelo"):
            assert governor.poll() == 1 and torch.get_num_threads() == 1
        assert "other programs keep 1.0 of 2 cores busy: torch runs on 1 thread(s)" in caplog.text
        clock.run(1.0, own_cores=1.0, other_cores=0.0)
        assert governor.poll() == 1  # within the period: no new reading
        clock.run(1.5, own_cores=2.0, other_cores=0.2)  # the other program ended; a little noise
        assert governor.poll() == 2 and torch.get_num_threads() == 2
        clock.run(2.0, own_cores=1.0, other_cores=3.0)  # more load than cores: still one thread
        assert governor.poll() == 1
        fixed = FixedThreads(2)
        clock.run(2.0, own_cores=1.0, other_cores=1.0)
        assert fixed.poll() == 2 and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_the_governor_reads_this_machine():
    """On Linux the readings are real: others' load is a number of cores between 0 and the count."""
    governor = ThreadGovernor(2, first_s=0.0)
    others = governor.others_busy(threads_module.time.monotonic() + 1.0)
    assert others is not None and 0.0 <= others <= threads_module.usable_cores() + 0.5
