"""Which plant effects are on, and their parameters (the ``[effects]`` part of a scenario).

The sections are generated from the effect registry (:mod:`cosim.physics.registry`): one section per
declared effect with a ``config`` class name, with ``enabled`` and one field per parameter, its default,
unit and physical range from the declaration — so the file format, the FMU and identification can never
disagree. A scalar parameter is a number, a vec3 a list of three, a per-rotor parameter a list (rotor 1 first;
missing rotors keep the default). The model documentation of each effect is in its module under
``cosim/physics/effects`` and the table in ``docs/effects.md``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, create_model

from cosim.physics import registry
from cosim.physics.effects import Effect, Param


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    enabled: bool = False


def _field(p: Param) -> tuple[Any, Any]:
    description = f"{p.description} [{p.unit}]"
    bounds: dict[str, Any] = {}
    if p.min is not None:
        bounds["ge"] = p.min
    if p.max is not None:
        bounds["le"] = p.max
    if p.shape == "scalar":
        return float, Field(default=p.default, description=description, **bounds)
    if p.shape == "vec3":
        item = Annotated[float, Field(**bounds)]
        return tuple[item, item, item], Field(default=p.default, description=description)
    # Per-rotor lists: length and range are checked against the vehicle by the scenario (cosim.scenario.room),
    # which names the rotor in its message.
    return list[float], Field(default_factory=list, description=description + ", per rotor")


def section_class(e: Effect) -> type[_Section]:
    """The pydantic section of one effect, named by its declaration (e.g. ``GroundEffect``)."""
    fields: dict[str, Any] = {p.key: _field(p) for p in e.params}
    cls = create_model(e.config, __base__=_Section, __doc__=e.summary, **fields)
    cls.__module__ = __name__
    return cls


_SECTIONS: dict[str, type[_Section]] = {e.name: section_class(e) for e in registry.configurable()}
globals().update({cls.__name__: cls for cls in _SECTIONS.values()})  # GroundEffect, WallEffect, … importable


class _EffectsBase(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    @classmethod
    def all_on(cls) -> Effects:
        """Every effect enabled with its default parameters (tests and benchmarks)."""
        return cls(**{name: section(enabled=True) for name, section in _SECTIONS.items()})  # type: ignore[return-value]

    def section(self, name: str) -> _Section:
        """The section of effect ``name``."""
        value: _Section = getattr(self, name)
        return value


if TYPE_CHECKING:  # the sections are generated: to a type checker every section and its fields are Any

    class Effects(_EffectsBase):
        """All effect switches; everything off by default (a plain rigid body with lagged rotors)."""

        def __getattr__(self, name: str) -> Any: ...

    def __getattr__(name: str) -> Any: ...
else:
    Effects = create_model(
        "Effects", __base__=_EffectsBase,
        __doc__="All effect switches; everything off by default (a plain rigid body with lagged rotors).",
        **{name: (cls, cls()) for name, cls in _SECTIONS.items()},
    )
    Effects.__module__ = __name__
