"""A constant force along each rotor's axis (the thesis's virtual 2.6 N on rotors 3 and 6, §5.2).

It models a payload, a tether or a miscalibrated motor: the offset acts through the rotor's allocation column.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca

from cosim.physics.effects import Effect, EffectContext, Param


def _term(ctx: EffectContext, v: Mapping[str, Any]) -> Any:
    wrench = ca.SX.zeros(6)
    for column, offset in zip(ctx.columns, v["offsets"]):
        wrench += column * offset
    return wrench


EFFECT = Effect(
    "force_offset", 70, "live", "per-rotor constant force along the rotor axis",
    params=(Param("offsets", 0.0, "N", "constant force added along the axis (force_offset effect)", -100.0, 100.0,
                  shape="rotor", fmu="rotor[{i}].force_offset"),),
    term=_term, config="ForceOffset", fmu_enabled=1.0,
)
