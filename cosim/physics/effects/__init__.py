"""Environment and vehicle-fault effects, one module each, as CasADi terms with explicit parameters.

Each effect returns a body-frame wrench ``[F; τ]`` about the declared body origin, so its contribution can be
reported separately (FMU diagnostics, identification ground truth) and summed by the plant. Parameters are
plain arguments, not the plant's parameter vector, so identification can make them free symbols.
"""

from __future__ import annotations

from dataclasses import dataclass

from cosim.physics.types import Expr


@dataclass(frozen=True)
class RotorContext:
    """Where the rotors are and what they push, evaluated once per model evaluation and shared by effects."""

    rotation: Expr  # body -> world
    positions: list[Expr]  # hub positions, body frame, about the declared origin
    axes: list[Expr]  # unit thrust axes, body frame
    hubs_world: list[Expr]  # hub positions, world frame
    active: list[Expr]  # 1 for a rotor that exists, else 0
    thrust: list[Expr]  # force each rotor makes out of proximity (after efficiency), N
    radius: Expr  # rotor radius R, m
