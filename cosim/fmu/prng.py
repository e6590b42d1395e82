"""Bit-exact Python twin of the FMU's seeded generator (fmus/src/prng.h), for reference simulations.

splitmix64 (Steele, Lea & Flood 2014) for the bits; standard normals by the ziggurat method (Marsaglia & Tsang
2000, in Doornik's 2005 ZIGNOR layout, 128 layers). The ziggurat needs no transcendental function on ~99 % of
draws, where Box–Muller needs a log and a cosine on every one: the normals were ~18 % of the FMU's tick. The
layer tables are computed here once and written into the FMU's generated C (``cosim.fmu.build``), so the C
generator reads exactly these bits.
"""

from __future__ import annotations

import math

_MASK = (1 << 64) - 1
STREAM_TURBULENCE = 1
STREAM_SENSOR = 2

#: Ziggurat layout for 128 layers (Doornik 2005): the base layer's right edge R and each layer's area V.
ZIGGURAT_LAYERS = 128
ZIGGURAT_R = 3.442619855899
ZIGGURAT_V = 9.91256303526217e-3
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53


def ziggurat_tables() -> tuple[list[float], list[float]]:
    """(x, ratio): the layers' right edges x[0..128] (x[0] the base layer's equivalent width, x[128] = 0) and
    ratio[i] = x[i+1] / x[i], the part of layer i that lies wholly under the density."""
    x = [0.0] * (ZIGGURAT_LAYERS + 1)
    f = math.exp(-0.5 * ZIGGURAT_R * ZIGGURAT_R)
    x[0] = ZIGGURAT_V / f
    x[1] = ZIGGURAT_R
    for i in range(2, ZIGGURAT_LAYERS):
        x[i] = math.sqrt(-2.0 * math.log(ZIGGURAT_V / x[i - 1] + f))
        f = math.exp(-0.5 * x[i] * x[i])
    return x, [x[i + 1] / x[i] for i in range(ZIGGURAT_LAYERS)]


_X, _RATIO = ziggurat_tables()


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
        return ((self.next() >> 11) + 0.5) * _TO_UNIT

    def _tail(self, negative: bool) -> float:
        """A normal beyond ±R (Marsaglia 1964): the base layer's part outside its rectangle."""
        while True:
            x = math.log(self.uniform()) / ZIGGURAT_R
            y = math.log(self.uniform())
            if not -2.0 * y < x * x:
                return x - ZIGGURAT_R if negative else ZIGGURAT_R - x

    def normal(self) -> float:
        """One standard normal. One 64-bit draw gives the layer (its low 7 bits) and the signed abscissa (its
        high 53 bits); a second uniform is drawn only in a layer's wedge, a log only in the tail."""
        while True:
            bits = self.next()
            i = bits & 0x7F
            u = 2.0 * (((bits >> 11) + 0.5) * _TO_UNIT) - 1.0
            if abs(u) < _RATIO[i]:
                return u * _X[i]
            if i == 0:
                return self._tail(u < 0.0)
            x = u * _X[i]
            f0 = math.exp(-0.5 * (_X[i] * _X[i] - x * x))
            f1 = math.exp(-0.5 * (_X[i + 1] * _X[i + 1] - x * x))
            if f1 + self.uniform() * (f0 - f1) < 1.0:
                return x

    def normals(self, n: int) -> list[float]:
        return [self.normal() for _ in range(n)]


def stream(seed: int, purpose: int) -> SplitMix64:
    """The generator the FMU uses for ``purpose`` (STREAM_*) under ``seed`` (an FMI Integer, 32 bit)."""
    s = SplitMix64((seed & 0xFFFFFFFF) ^ ((purpose * 0xD1B54A32D192ED03) & _MASK))
    return SplitMix64(s.next())
