"""The ``[reference]`` table of a scenario (and of a ``set_reference`` event): a tagged union on ``kind``.

Each spec validates its own numbers and builds the runtime trajectory of :mod:`cosim.scenario.reference`;
whether it stays inside the room is checked once the environment is loaded (:mod:`cosim.scenario.room`).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, Field, model_validator

from cosim.config.errors import LocatedValueError
from cosim.config.loading import FiniteFloat, Vec3
from cosim.scenario.fields import FORBID, Positive, PositiveTime, StrictBool, array_length
from cosim.scenario.reference import Circle, Hover, Lemniscate, Reference, Waypoints

__all__ = [
    "MAX_REFERENCE_ACCELERATION",
    "MAX_WAYPOINTS",
    "REFERENCE_KINDS",
    "CircleSpec",
    "HoverSpec",
    "LemniscateSpec",
    "ReferenceSpec",
    "WaypointsSpec",
]

MAX_WAYPOINTS = 10_000
#: Peak reference acceleration beyond which a trajectory is surely a unit mistake (about 100 g), m/s².
MAX_REFERENCE_ACCELERATION = 1000.0


def _check_acceleration(peak: float, field: str, formula: str) -> None:
    """Reject trajectories no multirotor can fly (and infinite accelerations in the state messages)."""
    if not peak <= MAX_REFERENCE_ACCELERATION:
        raise LocatedValueError((field,), f"peak acceleration {formula} = {peak:.4g} m/s² is more than "
                                          f"{MAX_REFERENCE_ACCELERATION:g} m/s² (a unit mistake?)")


class _ReferenceBase(BaseModel):
    model_config = FORBID

    yaw: FiniteFloat = 0.0

    def build(self, t0: float = 0.0) -> Reference:
        """The trajectory (``cosim.scenario.reference``), its clock starting at ``t0``."""
        raise NotImplementedError


class HoverSpec(_ReferenceBase):
    """Hold one point."""

    kind: Literal["hover"]
    position: Vec3

    def build(self, t0: float = 0.0) -> Reference:
        return Hover(self.position, self.yaw)


class WaypointsSpec(_ReferenceBase):
    """Rest-to-rest minimum-jerk segments between successive points, holding the last."""

    kind: Literal["waypoints"]
    points: Annotated[tuple[Vec3, ...], array_length("points [x, y, z]", 1, MAX_WAYPOINTS)]
    segment_time: PositiveTime

    def build(self, t0: float = 0.0) -> Reference:
        return Waypoints(self.points, self.segment_time, self.yaw, t0)

    @model_validator(mode="after")
    def _flyable(self) -> WaypointsSpec:
        longest = max((math.dist(a, b) for a, b in zip(self.points[:-1], self.points[1:])), default=0.0)
        # Peak of the minimum-jerk acceleration: 10/√3 Δ/T² at τ = (3 − √3)/6.
        _check_acceleration(10.0 / math.sqrt(3.0) * longest / self.segment_time**2, "segment_time",
                            "10/√3 · longest segment / segment_time²")
        return self


class CircleSpec(_ReferenceBase):
    """A horizontal circle, counter-clockwise seen from above, from ``center + (radius, 0, 0)``."""

    kind: Literal["circle"]
    center: Vec3
    radius: Positive
    period: PositiveTime
    face_velocity: StrictBool = False

    def build(self, t0: float = 0.0) -> Reference:
        return Circle(self.center, self.radius, self.period, self.yaw, self.face_velocity, t0)

    @model_validator(mode="after")
    def _flyable(self) -> CircleSpec:
        _check_acceleration(self.radius * (2.0 * math.pi / self.period) ** 2, "period", "radius · (2π/period)²")
        return self


class LemniscateSpec(_ReferenceBase):
    """Gerono's figure eight x = a sin θ, y = (a/2) sin 2θ about ``center`` (``a`` the half-width)."""

    kind: Literal["lemniscate"]
    center: Vec3
    a: Positive
    period: PositiveTime

    def build(self, t0: float = 0.0) -> Reference:
        return Lemniscate(self.center, self.a, self.period, self.yaw, t0)

    @model_validator(mode="after")
    def _flyable(self) -> LemniscateSpec:
        _check_acceleration(math.sqrt(5.0) * self.a * (2.0 * math.pi / self.period) ** 2, "period",
                            "√5 · a · (2π/period)²")
        return self


ReferenceSpec = Annotated[HoverSpec | WaypointsSpec | CircleSpec | LemniscateSpec, Field(discriminator="kind")]
#: The tags of :data:`ReferenceSpec`, in the order error messages list them.
REFERENCE_KINDS = ("hover", "waypoints", "circle", "lemniscate")
