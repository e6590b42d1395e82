"""Which plant effects are on, and their parameters (the ``[effects]`` part of a scenario).

Defaults, ranges and descriptions come from the plant's parameter table (``cosim.physics.params``), so the
file format and the FMU can never disagree on them. Every section has ``enabled``; the model documentation
of each effect is in its module under ``cosim/physics/effects``.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from cosim.physics.params import PARAM_INDEX, PARAMS


def _field(name: str, **overrides: Any) -> Any:
    spec = PARAMS[PARAM_INDEX[name]]
    kwargs: dict[str, Any] = {"default": spec.default, "description": f"{spec.description} [{spec.unit}]"}
    if spec.min is not None:
        kwargs["gt" if spec.min_exclusive else "ge"] = spec.min
    if spec.max is not None:
        kwargs["le"] = spec.max
    kwargs.update(overrides)
    return Field(**kwargs)


def _vec(prefix: str) -> Any:
    default = tuple(PARAMS[PARAM_INDEX[f"{prefix}.{c}"]].default for c in "xyz")
    return Field(default=default, description=f"{prefix} (x, y, z)")


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    enabled: bool = False


class GroundEffect(_Section):
    body_coefficient: float = _field("ground.body_coefficient")
    z_min_ratio: float = _field("ground.z_min_ratio")


class CeilingEffect(_Section):
    gain: float = _field("ceiling.gain")
    d_min_ratio: float = _field("ceiling.d_min_ratio")


class WallEffect(_Section):
    attraction: float = _field("wall.attraction")
    thrust_loss: float = _field("wall.thrust_loss")
    d_min_ratio: float = _field("wall.d_min_ratio")


class Turbulence(_Section):
    force_base: float = _field("turbulence.force_base")
    force_proximity: float = _field("turbulence.force_proximity")
    torque_base: float = _field("turbulence.torque_base")
    torque_proximity: float = _field("turbulence.torque_proximity")
    hf_torque_base: float = _field("turbulence.hf_torque_base")
    hf_torque_proximity: float = _field("turbulence.hf_torque_proximity")
    lf_corner: float = _field("turbulence.lf_corner")
    hf_center: float = _field("turbulence.hf_center")
    hf_bandwidth: float = _field("turbulence.hf_bandwidth")
    proximity_length: float = _field("turbulence.proximity_length")


class Drag(_Section):
    coefficient: tuple[float, float, float] = _vec("drag.coefficient")
    wind: tuple[float, float, float] = _vec("wind")


class RotorLoss(_Section):
    """Per-rotor thrust efficiency, rotor 1 first; missing rotors keep 1.0."""

    efficiency: list[float] = Field(default_factory=list)


class ForceOffset(_Section):
    """Per-rotor constant force along the axis (the thesis's virtual 2.6 N on rotors 3 and 6)."""

    offsets: list[float] = Field(default_factory=list)


class ComOffset(_Section):
    offset: tuple[float, float, float] = _vec("com_offset")


class SensorNoise(_Section):
    position: float = _field("noise.position")
    attitude: float = _field("noise.attitude")
    velocity: float = _field("noise.velocity")
    angular_rate: float = _field("noise.angular_rate")


class Effects(BaseModel):
    """All effect switches; everything off by default (a plain rigid body with lagged rotors)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    ground: GroundEffect = GroundEffect()
    ceiling: CeilingEffect = CeilingEffect()
    wall: WallEffect = WallEffect()
    turbulence: Turbulence = Turbulence()
    drag: Drag = Drag()
    rotor_loss: RotorLoss = RotorLoss()
    force_offset: ForceOffset = ForceOffset()
    com_offset: ComOffset = ComOffset()
    noise: SensorNoise = SensorNoise()

    @classmethod
    def all_on(cls) -> Effects:
        """Every effect enabled with its default parameters (tests and benchmarks)."""
        sections = {name: field.annotation().model_copy(update={"enabled": True})  # type: ignore[misc]
                    for name, field in cls.model_fields.items()}
        return cls(**sections)
