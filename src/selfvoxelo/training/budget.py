"""Fitting the one-cycle schedule to a time budget (`train --minutes`).

A one-cycle schedule must know its length before it starts, but a step's time is only known once
the run is going: loading, the optimiser, logs and checkpoints all count, and so does whatever else
the machine is doing. A throwaway timing of three steps before the run missed by -28 % to +7 % of
the budget (README). So the run starts on the config's `train.max_steps` and re-plans from its own
measured rate: early (step 40, while the warm-up has hardly begun, so the change of its length
moves the rate little), at the end of the warm-up, and at a quarter, half and three quarters of
the anneal, each from the rate since the plan before. The machine's speed drifts within a run:
one planned 1591 steps at 1.00 s a step at the end of its warm-up, then ran at 0.86 s and ended
at 25.2 of its 30 minutes. From the end of the warm-up on, a new length keeps the rate where it
is: the schedule's anneal is stretched or shrunk from the current step on (`pct_keeping_rate`).
"""

from __future__ import annotations

import math

import torch

TIMED_FROM = 10  # steps left out of the rate: the loader and caches warm up
FIRST_PLAN = 40  # step of the first re-plan
SAFETY = 0.98  # share of the remaining time planned: the budget check stops the run anyway
ANNEAL_PLANS = (0.25, 0.5, 0.75)  # shares of the anneal at which the run re-plans again


def steps_that_fit(
    step: int,
    elapsed_s: float,
    per_step_s: float,
    budget_s: float,
    cap: int,
    validation_s: float = 0.0,
    validate_every: int = 0,
) -> int:
    """Total steps of a run at `step` after `elapsed_s` of its `budget_s`, at `per_step_s`: the steps
    done and those the remaining time holds, at most `cap`, and at least one more. Validations of
    `validation_s` every `validate_every` steps, and one at the end, take their share of the time."""
    if validation_s and validate_every:
        per_step_s += validation_s / validate_every
        budget_s -= validation_s
    remaining = max(budget_s - elapsed_s, 0.0)
    return max(step + 1, min(cap, step + int(SAFETY * remaining / max(per_step_s, 1e-9))))


def one_cycle(optimizer, max_lr: list[float], total_steps: int, pct_start: float, at_step: int = 0):
    """OneCycleLR over `total_steps`, standing at `at_step` (the optimiser's learning rates set to it).
    From a later step it resumes a schedule: it needs the groups' initial_lr, which the first one set."""
    return torch.optim.lr_scheduler.OneCycleLR(
        optimizer, max_lr=max_lr, total_steps=total_steps, pct_start=pct_start, last_epoch=at_step - 1
    )


def warmup_end(scheduler) -> float:
    """The step at which a one-cycle schedule peaks: pct_start x total - 1 (re-plans move it)."""
    return float(scheduler.state_dict()["_schedule_phases"][0]["end_step"])


def anneal_share(step: int, total_steps: int, peak: float) -> float:
    """How far `step` is through the anneal of a schedule of `total_steps` peaking at `peak` (negative
    within the warm-up), as OneCycleLR reckons it."""
    return (step - peak) / (total_steps - 1 - peak)


def pct_keeping_rate(step: int, share: float, total_steps: int) -> float:
    """The pct_start of a one-cycle schedule of `total_steps` that stands `share` of the way through
    its anneal at `step`: the rate and momentum there stay as they are, and the rest of the anneal
    takes the new length. The warm-up, already run, is moved to fit (at share 0 it ends at `step`)."""
    peak = (step - share * (total_steps - 1)) / (1 - share)
    return (peak + 1) / total_steps


def longest_keeping_rate(step: int, share: float) -> float:
    """The most steps `pct_keeping_rate` can give a schedule at `step`, `share` through its anneal
    (OneCycleLR wants pct_start >= 0): late in the anneal a run can stretch it only a little."""
    return math.inf if share <= 0 else int((step + 1 - share) / share) + 1


def next_plan(step: int, first_step: int, total_steps: int, peak: float, plans_done: int) -> int | None:
    """The step of the next re-plan after `step`, or None, for a process that began at `first_step` (a
    resumed run times its own steps) on a schedule of `total_steps` peaking at `peak`: FIRST_PLAN
    steps in and the end of the warm-up (`plans_done` of those two made), then ANNEAL_PLANS of the
    anneal, each timed over as many steps as the early plan at least; never within the steps left
    out of the rate, nor at the schedule's last step."""
    end = math.floor(peak)  # OneCycleLR peaks at step pct_start * total - 1
    candidates = [c for c in (first_step + FIRST_PLAN, end)[plans_done:] if step < c <= end]
    now = max(anneal_share(step, total_steps, peak), 0.0)
    candidates += [
        max(math.ceil(peak + share * (total_steps - 1 - peak)), step + FIRST_PLAN - TIMED_FROM)
        for share in ANNEAL_PLANS
        if share > now + 0.01
    ]
    candidates = [c for c in candidates if step < c < total_steps - 1 and c > first_step + TIMED_FROM]
    return min(candidates, default=None)
