"""Gentle terrain: a smooth height field z = h(x, y) (a few long sinusoids), with its gradient.

Slopes stay below a few percent, so roads follow the ground and the ego car pitches and rolls
with it. Amplitude 0 gives flat ground at z = 0.
"""

from __future__ import annotations

import numpy as np

from .random_streams import Stream, generator

_RELATIVE_WAVELENGTHS = np.array([1.0, 0.63, 0.41])
_WEIGHTS = np.array([0.6, 0.3, 0.15])


class Terrain:
    def __init__(self, amplitude: float, wavelength: float, seed: int, sequence: int):
        rng = generator(seed, sequence, Stream.TERRAIN)
        angles = rng.uniform(0.0, 2.0 * np.pi, 3)
        k = 2.0 * np.pi / (wavelength * _RELATIVE_WAVELENGTHS)
        self.wave_vectors = np.stack([k * np.cos(angles), k * np.sin(angles)], axis=1)  # [3, 2]
        self.phases = rng.uniform(0.0, 2.0 * np.pi, 3)
        self.amplitudes = amplitude * _WEIGHTS
        self.flat = amplitude == 0.0

    def _arguments(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        return x[..., None] * self.wave_vectors[:, 0] + y[..., None] * self.wave_vectors[:, 1] + self.phases

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        if self.flat:
            return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape)
        # einsum, not `@`: no BLAS threads, which spin after a large product (simulator.py)
        return np.einsum("...k,k->...", np.sin(self._arguments(x, y)), self.amplitudes)

    def gradient(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """dh/dx, dh/dy stacked on the last axis."""
        if self.flat:
            return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape + (2,))
        c = np.cos(self._arguments(x, y)) * self.amplitudes
        return np.einsum("...k,kj->...j", c, self.wave_vectors)
