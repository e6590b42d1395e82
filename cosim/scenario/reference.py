"""Reference trajectories: position, velocity, acceleration and yaw as analytic functions of time.

The master evaluates the active reference once per control tick (every 4 ms), so :meth:`Reference.at` is pure
float arithmetic plus three small numpy arrays — a few µs, no pydantic, no allocation beyond the sample. Every
velocity and acceleration is the exact derivative of the position (the tests compare them with central
differences), so a controller with feed-forward sees a consistent trajectory.

Time is the scenario's simulation time in s. Each reference has its own start time ``t0`` (its clock starts
there: a reference set by an event at ``t0`` begins at its own beginning). Before ``t0`` a reference holds its
start point (waypoints) or simply runs its periodic formula backwards (circle, lemniscate); the master never
asks for it, because a :class:`Transition` hands over at ``t0``.

Yaw is in rad, wrapped to [-π, π) where it is computed (``face_velocity``, transitions); fixed yaws are passed
through as given. The sample layout of :meth:`ReferenceSample.as_array` is the StateMsg reference
``[px, py, pz, vx, vy, vz, ax, ay, az, yaw]``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from cosim.scenario.reference_specs import ReferenceSpec

__all__ = [
    "Circle",
    "Hover",
    "Lemniscate",
    "Reference",
    "ReferenceSample",
    "Transition",
    "Waypoints",
    "build_reference",
    "minimum_jerk",
    "switch_reference",
    "wrap_angle",
]

_TWO_PI = 2.0 * math.pi


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped to [-π, π)."""
    return (angle + math.pi) % _TWO_PI - math.pi


def minimum_jerk(tau: float) -> tuple[float, float, float]:
    """Minimum-jerk weight s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its derivatives ds/dτ, d²s/dτ², τ clipped to [0, 1].

    s goes 0 → 1 with zero first and second derivative at both ends: the smoothest rest-to-rest profile.
    """
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = tau * tau
    t3 = t2 * tau
    s = t3 * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2)
    return s, ds, dds


def _frozen(v: Sequence[float] | np.ndarray) -> np.ndarray:
    """A read-only float copy: constant samples are shared between calls and must not be mutated by a caller."""
    a = np.array(v, dtype=float)
    a.flags.writeable = False
    return a


_ZERO3 = _frozen((0.0, 0.0, 0.0))


class ReferenceSample(NamedTuple):
    """The reference at one instant: world position p (m), velocity v (m/s), acceleration a (m/s²), yaw (rad)."""

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    yaw: float

    def as_array(self) -> np.ndarray:
        """``[p, v, a, yaw]`` as a fresh (10,) float array: the StateMsg reference layout."""
        out = np.empty(10)
        out[0:3] = self.p
        out[3:6] = self.v
        out[6:9] = self.a
        out[9] = self.yaw
        return out


class Reference(ABC):
    """A reference trajectory; ``at(t)`` is called every control tick, so implementations stay float-only."""

    @abstractmethod
    def at(self, t: float) -> ReferenceSample:
        """The reference at simulation time ``t`` (s)."""


class Hover(Reference):
    """Hold ``position`` (m, world) with heading ``yaw`` (rad); the same read-only sample every call."""

    def __init__(self, position: Sequence[float], yaw: float = 0.0) -> None:
        self._sample = ReferenceSample(_frozen(position), _ZERO3, _ZERO3, float(yaw))

    def at(self, t: float) -> ReferenceSample:
        return self._sample


class Waypoints(Reference):
    """Rest-to-rest minimum-jerk segments through ``points``, ``segment_time`` s each, starting at ``t0``.

    Segment i runs from points[i] to points[i+1] over [t0 + i T, t0 + (i+1) T] with zero velocity and
    acceleration at every point (the path is the straight line between them); before ``t0`` the reference holds
    the first point and after the last segment the last one.
    """

    def __init__(self, points: Sequence[Sequence[float]], segment_time: float, yaw: float = 0.0,
                 t0: float = 0.0) -> None:
        if len(points) < 1:
            raise ValueError("waypoints need at least one point")
        if not segment_time > 0:
            raise ValueError(f"segment_time must be > 0 (got {segment_time!r})")
        self._points = [_frozen(p) for p in points]
        self._deltas = [b - a for a, b in zip(self._points[:-1], self._points[1:])]
        self._T = float(segment_time)
        self._t0 = float(t0)
        self._yaw = float(yaw)
        self._first = ReferenceSample(self._points[0], _ZERO3, _ZERO3, self._yaw)
        self._last = ReferenceSample(self._points[-1], _ZERO3, _ZERO3, self._yaw)

    @property
    def end_time(self) -> float:
        """When the last point is reached (s)."""
        return self._t0 + self._T * len(self._deltas)

    def at(self, t: float) -> ReferenceSample:
        local = (t - self._t0) / self._T
        if local <= 0.0:
            return self._first
        i = int(local)
        if i >= len(self._deltas):
            return self._last
        s, ds, dds = minimum_jerk(local - i)
        d = self._deltas[i]
        T = self._T
        return ReferenceSample(self._points[i] + s * d, (ds / T) * d, (dds / (T * T)) * d, self._yaw)


class Circle(Reference):
    """Counter-clockwise (seen from above) circle of ``radius`` m about ``center``, in the plane z = center z.

    Starts at center + (radius, 0, 0) at ``t0`` and takes ``period`` s per revolution: speed 2πr/period,
    centripetal acceleration r ω². Yaw is fixed at ``yaw`` or, with ``face_velocity``, the direction of travel
    (θ + π/2, wrapped). The circle starts at full speed; fly into it with a ``set_reference`` transition.
    """

    def __init__(self, center: Sequence[float], radius: float, period: float, yaw: float = 0.0,
                 face_velocity: bool = False, t0: float = 0.0) -> None:
        if not radius > 0 or not period > 0:
            raise ValueError(f"radius and period must be > 0 (got {radius!r}, {period!r})")
        self._cx, self._cy, self._cz = (float(c) for c in center)
        self._r = float(radius)
        self._w = _TWO_PI / float(period)
        self._yaw = float(yaw)
        self._face = bool(face_velocity)
        self._t0 = float(t0)

    def at(self, t: float) -> ReferenceSample:
        th = self._w * (t - self._t0)
        c, s = math.cos(th), math.sin(th)
        r, w = self._r, self._w
        rw, rw2 = r * w, r * w * w
        yaw = wrap_angle(th + 0.5 * math.pi) if self._face else self._yaw
        return ReferenceSample(
            np.array((self._cx + r * c, self._cy + r * s, self._cz)),
            np.array((-rw * s, rw * c, 0.0)),
            np.array((-rw2 * c, -rw2 * s, 0.0)),
            yaw,
        )


class Lemniscate(Reference):
    """Figure-eight of Gerono in the horizontal plane through ``center``: x = a sin θ, y = (a/2) sin 2θ.

    ``a`` is the half-width in x (the half-height in y is a/2); θ = 2π (t − t0)/period, so one full figure
    eight takes ``period`` s. It starts at the crossing point (the centre) heading +x (velocity (aω, aω, 0)).
    """

    def __init__(self, center: Sequence[float], a: float, period: float, yaw: float = 0.0, t0: float = 0.0) -> None:
        if not a > 0 or not period > 0:
            raise ValueError(f"a and period must be > 0 (got {a!r}, {period!r})")
        self._cx, self._cy, self._cz = (float(c) for c in center)
        self._a = float(a)
        self._w = _TWO_PI / float(period)
        self._yaw = float(yaw)
        self._t0 = float(t0)

    def at(self, t: float) -> ReferenceSample:
        th = self._w * (t - self._t0)
        s1, c1 = math.sin(th), math.cos(th)
        s2, c2 = 2.0 * s1 * c1, c1 * c1 - s1 * s1
        a, w = self._a, self._w
        aw, aw2 = a * w, a * w * w
        return ReferenceSample(
            np.array((self._cx + a * s1, self._cy + 0.5 * a * s2, self._cz)),
            np.array((aw * c1, aw * c2, 0.0)),
            np.array((-aw2 * s1, -2.0 * aw2 * s2, 0.0)),
            self._yaw,
        )


class Transition(Reference):
    """Blend from ``old`` to ``new`` with a minimum-jerk weight s over [t0, t0 + duration], then ``new``.

    p = (1 − s) p_old + s p_new; v and a are the product-rule derivatives (ṡ (p_new − p_old) and
    2 ṡ (v_new − v_old) + s̈ (p_new − p_old) terms), so p, v and a are continuous at both ends. Yaw turns the
    short way round: yaw_old + s·wrap(yaw_new − yaw_old). Both references keep running during the blend.
    """

    def __init__(self, old: Reference, new: Reference, t0: float, duration: float) -> None:
        if not duration >= 0:
            raise ValueError(f"duration must be >= 0 (got {duration!r})")
        self.old, self.new = old, new
        self._t0 = float(t0)
        self._T = float(duration)
        self._end = self._t0 + self._T

    def at(self, t: float) -> ReferenceSample:
        if t >= self._end:
            return self.new.at(t)
        if t < self._t0:
            return self.old.at(t)
        s, ds, dds = minimum_jerk((t - self._t0) / self._T)
        ds /= self._T
        dds /= self._T * self._T
        o, n = self.old.at(t), self.new.at(t)
        dp = n.p - o.p
        p = o.p + s * dp
        v = o.v + s * (n.v - o.v) + ds * dp
        a = o.a + s * (n.a - o.a) + 2.0 * ds * (n.v - o.v) + dds * dp
        yaw = wrap_angle(o.yaw + s * wrap_angle(n.yaw - o.yaw))
        return ReferenceSample(p, v, a, yaw)


def build_reference(spec: ReferenceSpec, t0: float = 0.0) -> Reference:
    """The :class:`Reference` a validated ``[reference]`` spec describes, its clock starting at ``t0`` (s)."""
    return spec.build(t0)


def switch_reference(current: Reference, spec: ReferenceSpec, t0: float, transition: float) -> Reference:
    """What a ``set_reference`` event at ``t0`` makes the reference: a blend over ``transition`` s (0: a jump)."""
    new = build_reference(spec, t0)
    return Transition(current, new, t0, transition) if transition > 0 else new
