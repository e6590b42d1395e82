"""Bit-exact Python twin of the FMU's seeded generator (fmus/src/prng.h), for reference simulations.

splitmix64 (Steele, Lea & Flood 2014) and one Box–Muller normal per two draws, same streams per purpose.
"""

from __future__ import annotations

import math

_MASK = (1 << 64) - 1
STREAM_TURBULENCE = 1
STREAM_SENSOR = 2


class SplitMix64:
    def __init__(self, state: int) -> None:
        self.state = state & _MASK

    def next(self) -> int:
        self.state = (self.state + 0x9E3779B97F4A7C15) & _MASK
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
        return z ^ (z >> 31)

    def uniform(self) -> float:
        return ((self.next() >> 11) + 0.5) * (1.0 / 9007199254740992.0)

    def normal(self) -> float:
        u1 = self.uniform()
        u2 = self.uniform()
        return math.sqrt(-2.0 * math.log(u1)) * math.cos(6.283185307179586 * u2)

    def normals(self, n: int) -> list[float]:
        return [self.normal() for _ in range(n)]


def stream(seed: int, purpose: int) -> SplitMix64:
    """The generator the FMU uses for ``purpose`` (STREAM_*) under ``seed`` (an FMI Integer, 32 bit)."""
    s = SplitMix64((seed & 0xFFFFFFFF) ^ ((purpose * 0xD1B54A32D192ED03) & _MASK))
    return SplitMix64(s.next())
