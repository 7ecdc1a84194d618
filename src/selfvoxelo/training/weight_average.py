"""An exponential moving average of the network's weights over training (`train.ema_decay`).

Not in the paper: an average over the last hundreds of steps is the usual guard against ending a
run on a noisy step. It did not help our runs, so `small` leaves it off (docs/findings.md). The
average covers the float buffers too (batch-norm statistics), so that the averaged net is
consistent with itself; integer buffers (batch counts) are copied. Early on, when the average
would mostly remember the initial weights, the decay is (1 + n) / (10 + n) after n updates
(whichever is smaller), so it follows the weights until it has seen enough of them.
"""

from __future__ import annotations

import contextlib

import torch


class WeightAverage:
    def __init__(self, net: torch.nn.Module, decay: float):
        if not 0.0 < decay < 1.0:
            raise ValueError(f"ema_decay {decay} must lie in (0, 1)")
        self.decay = decay
        self.updates = 0
        self.average = {k: v.detach().clone() for k, v in net.state_dict().items()}

    def update(self, net: torch.nn.Module) -> None:
        self.updates += 1
        decay = min(self.decay, (1 + self.updates) / (10 + self.updates))
        with torch.no_grad():
            for key, value in net.state_dict().items():
                kept = self.average[key]
                if kept.is_floating_point():
                    kept.lerp_(value.detach(), 1.0 - decay)
                else:
                    kept.copy_(value)

    def state_dict(self) -> dict:
        return {"decay": self.decay, "updates": self.updates, "weights": self.average}

    def load_state_dict(self, state: dict) -> None:
        self.updates = int(state["updates"])
        for key, value in state["weights"].items():
            self.average[key].copy_(value)

    @contextlib.contextmanager
    def swapped_into(self, net: torch.nn.Module):
        """The averaged weights in `net` for the duration (validation scores what inference reads)."""
        trained = {k: v.detach().clone() for k, v in net.state_dict().items()}
        net.load_state_dict(self.average)
        try:
            yield net
        finally:
            net.load_state_dict(trained)
