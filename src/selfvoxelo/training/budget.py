"""Fitting the one-cycle schedule to a time budget (`train --minutes`).

A one-cycle schedule must know its length before it starts, but a step's time is only known once
the run is going: loading, the optimiser, logs and checkpoints all count, and so does whatever else
the machine is doing, and the machine's speed drifts within a run (docs/findings.md). So the run
starts on the config's `train.max_steps` and re-plans from its own measured rate: early (step 40,
while the warm-up has hardly begun, so the change of its length moves the rate little), at the end
of the warm-up, and at a quarter, half and three quarters of the anneal, each from the rate since
the plan before. From the end of the warm-up on, a new length keeps the rate where it is: the
schedule's anneal is stretched or shrunk from the current step on (`pct_keeping_rate`).
"""

from __future__ import annotations

import math

import torch

from ..errors import log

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


class BudgetPlanner:
    """Re-plans a run's one-cycle schedule to its `--minutes` budget from its own measured rate.

    `replanning` is off for a run without a budget, or whose `--max-steps` fixes its length; the
    budget still stops such a run when it is spent."""

    def __init__(self, minutes: float | None, replanning: bool, train_cfg, dist, device):
        self.minutes = minutes
        self.budget_s = minutes * 60.0 if minutes else math.inf
        self.replanning = replanning
        self.cfg = train_cfg
        self.dist = dist
        self.device = device

    def scheduler(self, optimizer, total_steps: int, at_step: int = 0, pct_start: float | None = None):
        cfg = self.cfg
        pct = cfg.pct_start if pct_start is None else pct_start
        return one_cycle(optimizer, [cfg.lr, cfg.uncertainty_lr], total_steps, pct, at_step)

    def begin(self, state: dict, scheduler) -> None:
        """A process (a new run or a resumed one) starts at `state`: it times its own steps."""
        self.first_step = state["step"]
        self.timed_from = None
        self.plans_done = 0
        self.replan_at = None
        if self.replanning:
            peak = warmup_end(scheduler)
            self.replan_at = next_plan(self.first_step, self.first_step, state["total_steps"], peak, 0)

    def out_of_time(self, state: dict) -> bool:
        return state["elapsed_s"] >= self.budget_s

    def after_step(self, state: dict, optimizer, scheduler, validations):
        """The scheduler to go on with: this one, or a re-planned one at a planning step."""
        step = state["step"]
        if not self.replan_at:
            return scheduler
        if step == self.first_step + TIMED_FROM:
            self.timed_from = (step, state["elapsed_s"], validations.total_s)
        if step != self.replan_at:
            return scheduler
        self.plans_done = 1 if step == self.first_step + FIRST_PLAN else 2
        scheduler = self._replanned(state, optimizer, scheduler, validations)
        self.timed_from = (step, state["elapsed_s"], validations.total_s)  # the next plan's rate
        self.replan_at = next_plan(step, self.first_step, state["total_steps"], warmup_end(scheduler), self.plans_done)
        return scheduler

    def _replanned(self, state: dict, optimizer, scheduler, validations):
        """Within the warm-up (the early plan) the schedule starts afresh on the new length; from the
        end of the warm-up on, the rate stays where it is and the rest of the anneal takes the new
        length, with room left for the validations to come."""
        step, total, peak = state["step"], state["total_steps"], warmup_end(scheduler)
        if step < math.floor(peak):
            state["total_steps"] = self._plan(state, validations.total_s)
            return self.scheduler(optimizer, state["total_steps"], step)
        share = max(anneal_share(step, total, peak), 0.0)
        planned = self._plan(state, validations.total_s, validations.last_s or 0.0)
        longest = longest_keeping_rate(step, share)
        if planned > longest:
            log.info(
                "step %d: the anneal, %.0f %% done, stretches to %d steps at most without a jump in the rate",
                step,
                100 * share,
                longest,
            )
        state["total_steps"] = min(planned, longest)
        pct = pct_keeping_rate(step, share, state["total_steps"])
        return self.scheduler(optimizer, state["total_steps"], step, pct)

    def _plan(self, state: dict, validated_s: float, validation_s: float = 0.0) -> int:
        """The run's new length from its own rate, validations left out of it (all ranks agree on the
        shortest). A validation of `validation_s` is planned every validate_every steps and at the end."""
        from_step, from_s, from_validated = self.timed_from
        per_step = (state["elapsed_s"] - from_s - (validated_s - from_validated)) / (state["step"] - from_step)
        cap, every = self.cfg.max_steps, self.cfg.validate_every
        fit = steps_that_fit(state["step"], state["elapsed_s"], per_step, self.budget_s, math.inf, validation_s, every)
        steps = self.dist.min(min(fit, cap), self.device)
        log.info(
            "step %d: %.2f s a step%s, planning %d steps for %.1f min",
            state["step"],
            per_step,
            f" and {validation_s:.1f} s a validation" if validation_s else "",
            steps,
            self.budget_s / 60,
        )
        if fit > cap:  # say so, or a user reads the plan as filling the budget
            minutes = (state["elapsed_s"] + (cap - state["step"]) * (per_step + validation_s / (every or 1))) / 60
            log.warning(
                "the budget would hold %d steps, but train.max_steps caps the run at %d (about %.0f min): "
                "raise it in the config to use the whole budget",
                fit,
                cap,
                minutes,
            )
        return steps
