"""Probe: the selfvoxelo CLI with every batch norm of the loaded network normalising by the batch's
own statistics at inference instead of its running ones (test-time normalisation; not kept).

The shipped model's running statistics are its training towns'; on the highway, one plain pass
in training mode reads more of a step than in eval mode (docs/training_experiments.md). Any
command that loads a network runs so, e.g.

    PYTHONPATH=src python scripts/batch_statistics_probe.py benchmark --data D --sequences 01 --frames 0:300 --methods net --out OUT
"""

from __future__ import annotations

import sys
from pathlib import Path

from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from selfvoxelo.cli import main  # noqa: E402
from selfvoxelo.model import checkpoint  # noqa: E402

stored_statistics = checkpoint.load_model


def load_with_batch_statistics(*args, **kwargs):
    net = stored_statistics(*args, **kwargs)
    for module in net.modules():
        if isinstance(module, nn.modules.batchnorm._BatchNorm):
            module.track_running_stats = False  # with no running statistics, eval mode normalises by the batch's
            module.running_mean = module.running_var = None
    return net


if __name__ == "__main__":
    checkpoint.load_model = load_with_batch_statistics  # the odometry methods import it when they load
    sys.exit(main(sys.argv[1:]))
