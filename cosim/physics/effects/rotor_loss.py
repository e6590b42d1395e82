"""Rotor thrust loss (a damaged propeller, a weak motor): rotor i makes η_i γ_i instead of γ_i.

The lost force acts through the rotor's full allocation column (force, moment and reaction torque scale with
the rotor's thrust), and proximity effects see the reduced thrust.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca

from cosim.physics.effects import Candidate, Effect, EffectContext, Param
from cosim.physics.types import Expr


def thrust(gamma: Expr, efficiency: Expr, enabled: Expr) -> Expr:
    """Force a rotor makes from its (lagged) command γ: η γ when the effect is on, γ when off."""
    return (1.0 + enabled * (efficiency - 1.0)) * gamma


def _term(ctx: EffectContext, v: Mapping[str, Any]) -> Any:
    wrench = ca.SX.zeros(6)
    for column, gamma, efficiency in zip(ctx.columns, ctx.gamma, v["efficiency"]):
        wrench += column * (efficiency - 1.0) * gamma
    return wrench


EFFECT = Effect(
    "rotor_loss", 60, "live", "per-rotor thrust efficiency: rotor i makes efficiency × γ_i",
    params=(Param("efficiency", 1.0, "1", "thrust efficiency (rotor_loss effect): force = efficiency * gamma",
                  0.0, 2.0, shape="rotor"),),
    term=_term, config="RotorLoss", fmu_enabled=1.0,
    candidates=(Candidate("rotor_loss", ("efficiency",), ("efficiency",), per="rotor",
                          signature="rotor force [N]", linear=True),),
)
