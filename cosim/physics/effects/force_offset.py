"""A constant force along each rotor's axis (the thesis's virtual 2.6 N on rotors 3 and 6, §5.2).

It models a payload, a tether or a miscalibrated motor: the offset acts through the rotor's allocation column.
Identification looks for it per rotor, beside ``rotor_loss``: a loss scales with its rotor's own command, an
offset does not; and unlike a body-frame force bias it carries its rotor's moment, so the torques say which rotor.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca

from cosim.physics.effects import Candidate, Effect, EffectContext, Param, Scale


def _term(ctx: EffectContext, v: Mapping[str, Any]) -> Any:
    wrench = ca.SX.zeros(6)
    for column, offset in zip(ctx.columns, v["offsets"]):
        wrench += column * offset
    return wrench


def _physical(s: Scale) -> dict[str, tuple[float, float]]:
    return {"offset": (-0.3 * s.weight, 0.3 * s.weight)}  # as a force bias: beyond, it is not an offset


EFFECT = Effect(
    "force_offset", 70, "live", "per-rotor constant force along the rotor axis",
    params=(Param("offsets", 0.0, "N", "constant force added along the axis (force_offset effect)", -100.0, 100.0,
                  shape="rotor", fmu="rotor[{i}].force_offset"),),
    term=_term, config="ForceOffset", fmu_enabled=1.0,
    candidates=(Candidate("force_offset", ("offset",), ("offsets",), per="rotor", linear=True,
                          physical=_physical,
                          hints=(("rotor_loss", "vary the thrust (climb / descend): a loss scales with its rotor's "
                                                "command, an offset does not"),
                                 ("force_bias", "the torques tell them apart: an offset carries its rotor's moment, "
                                                "a body force none"))),),
)
