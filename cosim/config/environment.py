"""The declared environment (DESIGN.md §3 environment file): floor, ceiling, walls and known effect models.

Geometry is in the world frame (z up). Every surface is a plane given by a point and a unit normal pointing
into the room (the side the vehicle flies on); proximity effects (ground, ceiling, wall) are functions of the
distance to these planes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, NamedTuple

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationInfo,
    field_validator,
)

from cosim.config.errors import LocatedValueError
from cosim.config.loading import FiniteFloat, Pair, Vec3, check_unit, load_toml
from cosim.physics import registry
from cosim.physics.params import MAX_WALLS

_CANDIDATES = {c.name: c for _, c in registry.candidates()}


def _known_effect(name: str) -> str:
    if name not in _CANDIDATES:
        raise ValueError(f"unknown effect {name!r}; known: {', '.join(_CANDIDATES)}")
    return name


#: The effect vocabulary of DESIGN.md §3 (shared with the identification result): the registry's candidates.
EffectName = Annotated[str, AfterValidator(_known_effect)]

#: A [min, max] interval of world coordinates, m.
Extent = Pair


class Surface(NamedTuple):
    """A plane of the environment: label ("floor", "ceiling", "wall1".."wallN"), a point on it, inward normal."""

    label: str
    point: tuple[float, float, float]
    normal: tuple[float, float, float]


def _check_extent(v: Extent | None, axis: str) -> Extent | None:
    if v is not None and not v[0] < v[1]:
        raise ValueError(f"floor extent in {axis} must be [min, max] with min < max (got [{v[0]!r}, {v[1]!r}])")
    return v


class Floor(BaseModel):
    """The floor (or a platform) at height z; optionally bounded in world x and y (None = unbounded)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    z: FiniteFloat = 0.0
    x: Extent | None = None
    y: Extent | None = None

    @field_validator("x")
    @classmethod
    def _x_ordered(cls, v: Extent | None) -> Extent | None:
        return _check_extent(v, "x")

    @field_validator("y")
    @classmethod
    def _y_ordered(cls, v: Extent | None) -> Extent | None:
        return _check_extent(v, "y")


class Ceiling(BaseModel):
    """A horizontal ceiling at height z (normal pointing down, into the room)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    z: FiniteFloat


class Wall(BaseModel):
    """An infinite plane wall through ``point`` with unit ``normal`` pointing into the room."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    point: Vec3
    normal: Vec3

    @field_validator("normal")
    @classmethod
    def _normal_is_unit(cls, v: Vec3) -> Vec3:
        check_unit(v, "normal")
        return v


class DeclaredEffect(BaseModel):
    """An effect model the user already has (so the plant includes it and identification need not find it)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: EffectName
    params: dict[str, FiniteFloat] = Field(default_factory=dict)
    #: Rotor number (1..n, DESIGN.md §2 numbering) for per-rotor effects such as rotor_loss.
    rotor: Annotated[int, Strict()] | None = None
    #: Surface label (see :meth:`Environment.surfaces`) for proximity effects.
    surface: str | None = None

    @field_validator("rotor")
    @classmethod
    def _rotor_numbered_from_one(cls, v: int | None) -> int | None:
        if v is not None and v < 1:
            raise ValueError(f"rotor numbers start at 1 (got {v})")
        return v


# Which surfaces a proximity effect may name (its candidate's ``per``).
_SURFACE_KINDS = ("floor", "ceiling", "wall")


class Environment(BaseModel):
    """Declared geometry and effects. Field order matters: later validators read earlier fields."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    floor: Floor = Field(default_factory=Floor)
    ceiling: Ceiling | None = None
    walls: list[Wall] = Field(default_factory=list)
    effects: list[DeclaredEffect] = Field(default_factory=list)

    @field_validator("ceiling")
    @classmethod
    def _ceiling_above_floor(cls, v: Ceiling | None, info: ValidationInfo) -> Ceiling | None:
        floor = info.data.get("floor")
        if v is not None and isinstance(floor, Floor) and not v.z > floor.z:
            raise LocatedValueError(("z",), f"ceiling (z = {v.z!r}) must be above the floor (z = {floor.z!r})")
        return v

    @field_validator("walls")
    @classmethod
    def _wall_count(cls, v: list[Wall]) -> list[Wall]:
        if len(v) > MAX_WALLS:
            raise ValueError(f"at most {MAX_WALLS} walls (MAX_WALLS) are supported, this file has {len(v)}")
        return v

    @field_validator("effects")
    @classmethod
    def _effects_consistent(cls, v: list[DeclaredEffect], info: ValidationInfo) -> list[DeclaredEffect]:
        has_ceiling = info.data.get("ceiling") is not None
        walls = info.data.get("walls")
        n_walls = len(walls) if isinstance(walls, list) else None  # None: walls failed validation, skip checks
        labels = {"floor"} | ({"ceiling"} if has_ceiling else set())
        labels |= {f"wall{j}" for j in range(1, (n_walls or 0) + 1)}
        for i, effect in enumerate(v):
            per = _CANDIDATES[effect.name].per
            if per == "rotor" and effect.rotor is None:
                raise LocatedValueError((i, "rotor"), f"a {effect.name} effect must say which rotor (rotor = 1..n)")
            if "ceiling" in info.data and per == "ceiling" and not has_ceiling:
                raise LocatedValueError((i, "name"), f"a {effect.name} effect is declared but there is no ceiling")
            if n_walls == 0 and per == "wall":
                raise LocatedValueError((i, "name"), f"a {effect.name} effect is declared but there are no walls")
            if effect.surface is None or n_walls is None or "ceiling" not in info.data:
                continue
            if effect.surface not in labels:
                known = ", ".join(sorted(labels))
                raise LocatedValueError((i, "surface"), f"unknown surface {effect.surface!r} (known: {known})")
            kind = per if per in _SURFACE_KINDS else None
            if kind is not None and not effect.surface.startswith(kind):
                raise LocatedValueError(
                    (i, "surface"), f"a {effect.name} effect needs a {kind} surface (got {effect.surface!r})"
                )
        return v

    def surfaces(self) -> list[Surface]:
        """All planes with their inward normals: floor, then ceiling (if any), then walls as wall1..wallN."""
        f = self.floor
        fx = 0.5 * (f.x[0] + f.x[1]) if f.x is not None else 0.0
        fy = 0.5 * (f.y[0] + f.y[1]) if f.y is not None else 0.0
        out = [Surface("floor", (fx, fy, f.z), (0.0, 0.0, 1.0))]
        if self.ceiling is not None:
            out.append(Surface("ceiling", (0.0, 0.0, self.ceiling.z), (0.0, 0.0, -1.0)))
        for j, wall in enumerate(self.walls, start=1):
            out.append(Surface(f"wall{j}", wall.point, wall.normal))
        return out


def load_environment(path: str | Path) -> Environment:
    """Load and validate an environment file; any problem raises ConfigError naming the file and field."""
    return load_toml(path, Environment)
