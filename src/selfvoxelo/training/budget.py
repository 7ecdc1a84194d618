"""Fitting the one-cycle schedule to a time budget (`train --minutes`).

A one-cycle schedule must know its length before it starts, but a step's time is only known once
the run is going: loading, the optimiser, logs and checkpoints all count, and so does whatever else
the machine is doing. A throwaway timing of three steps before the run missed by -28 % to +7 % of
the budget (README). So the run starts on the config's `train.max_steps` and re-plans from its own
measured rate twice: early (step 40, while the warm-up has hardly begun, so the change of its
length moves the rate little) and at the end of the warm-up, which then stays where it is (the rate
at its peak) while the anneal takes the new length: no jump in the rate.
"""

from __future__ import annotations

import torch

TIMED_FROM = 10   # steps left out of the rate: the loader and caches warm up
FIRST_PLAN = 40   # step of the first re-plan
SAFETY = 0.98     # share of the remaining time planned: the budget check stops the run anyway


def steps_that_fit(step: int, elapsed_s: float, per_step_s: float, budget_s: float, cap: int,
                   validation_s: float = 0.0, validate_every: int = 0) -> int:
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
    return torch.optim.lr_scheduler.OneCycleLR(optimizer, max_lr=max_lr, total_steps=total_steps,
                                               pct_start=pct_start, last_epoch=at_step - 1)


def next_plan(step: int, first_step: int, total_steps: int, pct_start: float, plans_done: int) -> int | None:
    """The step of the next re-plan after `step`, or None, for a process that began at `first_step` (a
    resumed run times its own steps): FIRST_PLAN steps in, then the end of the warm-up, and only
    within the warm-up (once the anneal has begun a new length would jump the rate)."""
    warmup_end = int(pct_start * total_steps) - 1  # OneCycleLR peaks at step pct_start * total - 1
    for candidate in (first_step + FIRST_PLAN, warmup_end)[plans_done:]:
        if step < candidate <= warmup_end and candidate > first_step + TIMED_FROM:
            return candidate
    return None
