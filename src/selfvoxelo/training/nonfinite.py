"""Non-finite gradients: one is skipped (an SVD's near-equal singular values can make one), many in a
row mean the run has diverged and stop it with one line."""

from __future__ import annotations

from pathlib import Path

from ..errors import SelfVoxeLOError, log

NONFINITE_LIMIT = 10


class NonFiniteSteps:
    def __init__(self, last_checkpoint: Path, limit: int | None = None):
        self.last_checkpoint = last_checkpoint
        self.limit = limit or NONFINITE_LIMIT
        self.in_a_row = 0

    def allows(self, finite: bool, step: int, loss: float) -> bool:
        """Whether step `step`'s update may be applied. One NaN update would make every weight and
        every later checkpoint NaN; the gradient norm is the same on every rank, so all skip together."""
        if finite:
            self.in_a_row = 0
            return True
        self.in_a_row += 1
        log.warning("step %d: the gradient is not finite (loss %.4g); the update is skipped", step, loss)
        if self.in_a_row >= self.limit:
            raise SelfVoxeLOError(
                f"training diverged at step {step}: {self.in_a_row} steps in a row had non-finite gradients; "
                f"{self.last_checkpoint} holds the last checkpoint written before them, if any "
                "(lower train.lr, or check the data)"
            )
        return False
