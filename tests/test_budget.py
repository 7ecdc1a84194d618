"""Fitting the one-cycle schedule to a time budget: the plan follows the measured rate, and a
re-planned schedule continues the learning rate without a jump."""

import pytest
import torch

from selfvoxelo.training import budget


def test_the_plan_fills_the_remaining_time_at_the_measured_rate():
    # at 1.5 s a step, 1800 - 60 = 1740 s remain, 98 % of them planned: 1136 more steps
    assert budget.steps_that_fit(40, 60.0, 1.5, 1800.0, cap=5000) == 40 + int(0.98 * 1740 / 1.5)
    assert budget.steps_that_fit(40, 60.0, 1.5, 1800.0, cap=500) == 500
    # out of time already: the schedule ends with the next step rather than before the current one
    assert budget.steps_that_fit(40, 2000.0, 1.5, 1800.0, cap=5000) == 41
    # a 30 s validation every 100 steps adds 0.3 s to each, and the last one's 30 s come off the end
    assert budget.steps_that_fit(40, 60.0, 1.5, 1800.0, 5000, validation_s=30.0, validate_every=100) == 40 + int(
        0.98 * 1710 / 1.8
    )


def test_plans_come_early_then_at_the_end_of_the_warmup_then_through_the_anneal():
    # schedules of pct_start 0.1 peak at step 0.1 x total - 1
    assert budget.next_plan(0, 0, 3000, 299.0, plans_done=0) == budget.FIRST_PLAN
    assert budget.next_plan(40, 0, 2000, 199.0, plans_done=1) == 199
    # a quarter, half and three quarters of the anneal from step 199 to the last, 2099
    assert budget.next_plan(199, 0, 2100, 199.0, plans_done=2) == 674
    assert budget.next_plan(674, 0, 2100, 199.0, plans_done=2) == 1149
    assert budget.next_plan(1624, 0, 2100, 199.0, plans_done=2) is None
    # a run resumed within the warm-up times its own steps; one resumed past it, at a sixth of
    # the anneal, plans at the next quarter
    assert budget.next_plan(100, 100, 2000, 199.0, plans_done=0) == 140
    assert budget.next_plan(500, 500, 2000, 199.0, plans_done=0) == 649
    # a schedule whose warm-up ends before the early plan is planned at its end, one that ends
    # within the steps left out of the rate in its anneal
    assert budget.next_plan(0, 0, 300, 29.0, plans_done=0) == 29
    assert budget.next_plan(0, 0, 100, 9.0, plans_done=0) == 32


def rates(total, pct, steps, start=None):
    """Learning rates of steps 1..steps of a one-cycle schedule (optionally re-built at `start`)."""
    opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=1.0)
    sched = budget.one_cycle(opt, [1.0], total, pct)
    out = []
    for step in range(1, steps + 1):
        opt.step()
        sched.step()
        if start and step == start[0]:
            sched = budget.one_cycle(opt, [1.0], start[1], start[2] if start[2] else pct, at_step=step)
        out.append(opt.param_groups[0]["lr"])
    return out


def test_a_rebuilt_schedule_continues_the_rate():
    straight = rates(200, 0.1, 150)
    rebuilt = rates(200, 0.1, 150, start=(40, 200, None))
    assert rebuilt == pytest.approx(straight, rel=1e-9)
    # re-planned at the end of the warm-up with the warm-up kept there: the rate stays at its
    # peak and then anneals over the new length to one-cycle's final rate
    longer = rates(200, 0.1, 299, start=(19, 300, 20 / 300))
    assert longer[18] == pytest.approx(1.0, rel=1e-9) and max(longer) <= 1.0 + 1e-9
    assert all(b <= a + 1e-12 for a, b in zip(longer[18:], longer[19:]))
    assert longer[-1] < 1e-4


@pytest.mark.parametrize("total", [150, 220])  # the machine sped up, or slowed down
def test_a_plan_within_the_anneal_keeps_the_rate_and_fits_the_rest_to_the_new_length(total):
    straight = rates(200, 0.1, 199)
    share = budget.anneal_share(100, 200, 19.0)
    replanned = rates(200, 0.1, total - 1, start=(100, total, budget.pct_keeping_rate(100, share, total)))
    assert replanned[:100] == pytest.approx(straight[:100], rel=1e-9)
    assert all(b < a for a, b in zip(replanned[99:], replanned[100:]))
    assert replanned[-1] == pytest.approx(straight[-1], rel=1e-6)  # one-cycle's final rate, at the new end
    # OneCycleLR needs pct_start >= 0, which bounds how far a late anneal can stretch
    longest = budget.longest_keeping_rate(100, share)
    assert budget.pct_keeping_rate(100, share, longest) >= 0 > budget.pct_keeping_rate(100, share, longest + 1)
