"""What the diagnosis scripts share: a simulated or KITTI sequence with ground truth, named on the
command line (`--data ROOT --sequence NN`). The probes compare against the truth, so a sequence
without poses is refused in one line."""

from __future__ import annotations

import argparse
from pathlib import Path

from selfvoxelo.datasets import open_dataset
from selfvoxelo.errors import SelfVoxeLOError


def probe_parser(doc: str, sequence: str) -> argparse.ArgumentParser:
    """A parser described by the first line of `doc`, with --data and --sequence (default `sequence`)."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="dataset root with the sequence's ground truth")
    parser.add_argument("--sequence", default=sequence)
    return parser


def sequence_with_poses(data: Path, name: str):
    sequence = open_dataset(data, name)
    if sequence.poses is None:
        raise SelfVoxeLOError(f"{data}: sequence {name} has no poses to compare with")
    return sequence
