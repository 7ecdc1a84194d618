"""Deterministic randomness: everything a sequence holds is a function of (seed, sequence) alone.

Two kinds of stream:
- `generator(...)`: a NumPy Generator for one named piece of the world (a block, the route, the
  agents, the noise of one sweep), seeded from `SeedSequence([seed, sequence, tag, *keys])`, so a
  piece is the same whatever order the pieces are made in;
- `hash_uniform(...)`: a counter-based hash (splitmix64) that maps integer arrays (grid-line
  indices, cell indices) to uniform numbers in [0, 1) in one vectorised call, for attributes that
  are looked up at many points at once (line positions, road widths, districts).
"""

from __future__ import annotations

import enum
from functools import lru_cache

import numpy as np


class Stream(enum.IntEnum):
    """Tags that keep the streams of one sequence apart."""

    ROUTE = 1
    DRIVING = 2
    AGENTS = 3
    BLOCK = 4
    SWEEP = 5
    GRID = 6
    TERRAIN = 7
    SENSOR = 8  # the sensor's own errors, one draw per car
    RELIEF = 9  # the static relief of surfaces
    SWEEP_EFFECTS = 10  # per-sweep noise of the realistic effects (kept apart from SWEEP)
    TRAFFIC = 11  # stop-and-go slowdowns along the route
    DROPS = 12  # sweeps lost between those written


def zigzag(value: int) -> int:
    """Map any integer to a distinct non-negative one (SeedSequence takes no negative entropy)."""
    value = int(value)
    return 2 * value if value >= 0 else -2 * value - 1


def generator(seed: int, sequence: int, stream: Stream, *keys: int) -> np.random.Generator:
    entropy = [zigzag(seed), zigzag(sequence), int(stream), *(zigzag(k) for k in keys)]
    return np.random.default_rng(np.random.SeedSequence(entropy))


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def _mix(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@lru_cache(maxsize=4096)
def _base(seed: int, sequence: int, stream: int, channel: int) -> np.uint64:
    return np.random.SeedSequence([zigzag(seed), zigzag(sequence), stream, zigzag(channel)]).generate_state(
        1, np.uint64
    )[0]


def hash_uniform(seed: int, sequence: int, stream: Stream, channel: int, *indices: np.ndarray | int) -> np.ndarray:
    """Uniform [0, 1) numbers, one per element of the broadcast `indices`, fixed by all the keys."""
    base = _base(int(seed), int(sequence), int(stream), int(channel))
    arrays = np.broadcast_arrays(*[np.asarray(i, dtype=np.int64) for i in indices])
    with np.errstate(over="ignore"):
        h = np.full(arrays[0].shape, base, dtype=np.uint64)
        for index in arrays:
            h = _mix(h ^ (index.astype(np.uint64) + _GOLDEN))
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)
