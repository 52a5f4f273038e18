"""Seeded value noise on a random lattice table, evaluated anywhere (vectorised, float32)."""

from __future__ import annotations

import numpy as np

__all__ = ["NoiseTable"]

_TABLE = 1024
_MASK = _TABLE - 1


class NoiseTable:
    """Smooth value noise in [0, 1]: a random ``1024 x 1024`` lattice, bilinear with smoothstep.

    ``octave(x, y, wavelength, k)`` evaluates the field at world coordinates (metres) with a
    lattice spacing of ``wavelength`` metres; ``k`` picks an independent offset per octave.
    """

    def __init__(self, rng: np.random.Generator) -> None:
        self.table = rng.random((_TABLE, _TABLE), dtype=np.float32).ravel()
        self.offsets = rng.random((64, 2)) * _TABLE

    def octave(self, x: np.ndarray, y: np.ndarray, wavelength: float, k: int = 0) -> np.ndarray:
        """Noise at ``(x, y)`` metres with lattice spacing ``wavelength`` (independent per k)."""
        ox, oy = self.offsets[k % 64]
        u = np.multiply(x, 1.0 / wavelength, dtype=np.float32)
        u += np.float32(ox)
        v = np.multiply(y, 1.0 / wavelength, dtype=np.float32)
        v += np.float32(oy)
        iu = np.floor(u)
        iv = np.floor(v)
        u -= iu  # fractional parts
        v -= iv
        a = iu.astype(np.int32)
        a &= _MASK
        b = iv.astype(np.int32)
        b &= _MASK
        a1 = a + 1
        a1 &= _MASK
        b *= _TABLE
        b1 = b + _TABLE
        b1 &= _MASK * _TABLE
        t = self.table
        c00 = np.take(t, b + a)
        c10 = np.take(t, b + a1)
        c01 = np.take(t, b1 + a)
        c11 = np.take(t, b1 + a1)
        su = u * u * (3.0 - 2.0 * u)
        sv = v * v * (3.0 - 2.0 * v)
        c10 -= c00
        c10 *= su
        c00 += c10
        c11 -= c01
        c11 *= su
        c01 += c11
        c01 -= c00
        c01 *= sv
        c00 += c01
        out: np.ndarray = c00
        return out

    def fbm(
        self, x: np.ndarray, y: np.ndarray, wavelength: float, octaves: int, k: int = 0
    ) -> np.ndarray:
        """Fractal sum of ``octaves`` octaves (halving wavelength, halving amplitude), in [0, 1]."""
        total = np.zeros(np.shape(x), dtype=np.float32)
        amp, norm = 1.0, 0.0
        for i in range(octaves):
            total += amp * self.octave(x, y, wavelength / 2**i, k + i)
            norm += amp
            amp *= 0.5
        out: np.ndarray = total / norm
        return out
