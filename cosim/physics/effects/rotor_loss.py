"""Rotor thrust loss (a damaged propeller, a weak motor): rotor i makes η_i γ_i instead of γ_i.

The lost force acts through the rotor's full allocation column (force, moment and reaction torque scale with
the rotor's thrust), and proximity effects see the reduced thrust.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from cosim.physics.effects import Candidate, Effect, EffectContext, Param, Site
from cosim.physics.types import Expr


def thrust(gamma: Expr, efficiency: Expr, enabled: Expr) -> Expr:
    """Force a rotor makes from its (lagged) command γ: η γ when the effect is on (or has no switch), γ when off."""
    return efficiency * gamma if enabled is None else (1.0 + enabled * (efficiency - 1.0)) * gamma


def _term(ctx: EffectContext, v: Mapping[str, Any]) -> Any:
    wrench = ca.SX.zeros(6)
    for column, gamma, efficiency in zip(ctx.columns, ctx.gamma, v["efficiency"]):
        wrench += column * (efficiency - 1.0) * gamma
    return wrench


def _fit(ctx: EffectContext, sig: Any, site: Site, th: Any) -> Any:
    """One rotor's loss, (η − 1) γ_i G_i (the other rotors at η = 1)."""
    assert site.rotor is not None
    return (th[0] - 1.0) * sig.gamma[site.rotor] * site.columns[site.rotor]


def _trace(s: Any, site: Site) -> Any:
    return np.asarray(s.gamma[:, site.rotor])


EFFECT = Effect(
    "rotor_loss", 60, "live", "per-rotor thrust efficiency: rotor i makes efficiency × γ_i",
    params=(Param("efficiency", 1.0, "1", "thrust efficiency (rotor_loss effect): force = efficiency * gamma",
                  0.0, 2.0, shape="rotor"),),
    term=_term, config="RotorLoss", fmu_enabled=1.0,
    thrust=lambda gamma, v, i, on: thrust(gamma, v["efficiency"][i], on),
    candidates=(Candidate("rotor_loss", ("efficiency",), ("efficiency",), per="rotor",
                          signature="rotor {rotor} force [N]", linear=True, fit=_fit, trace=_trace, smooth=True,
                          physical=lambda s: {"efficiency": (0.05, 1.0)},
                          hints=(("torque_bias", "vary the thrust (climb / descend): a rotor loss scales with its "
                                                 "own command"),
                                 ("com_offset", "fly yaw turns and thrust changes"))),),
)
