"""A thrust that fades steadily through the flight (a battery's sag, motors heating up): identification only.

Every rotor makes ``(1 − rate · t) γ_i``, t the time since the log's first sample, so the term adds
``−rate t Σ γ_i G_i`` (force and torques, each rotor through its allocation column). No time-invariant effect
carries a residual that grows with time; a step (a payload dropped, a rotor damaged) is not a fade either, so the
search keeps this term only where the residual changes steadily (``Candidate.drift``).
"""

from __future__ import annotations

from typing import Any

import casadi as ca

from cosim.physics.effects import Candidate, Effect, EffectContext, Param, Scale, Site


def _fit(ctx: EffectContext, sig: Any, site: Site, th: Any) -> Any:
    rotors = sum((g * column for g, column in zip(sig.gamma, site.columns)), ca.DM.zeros(6))
    return -th[0] * sig.elapsed * rotors


def _physical(s: Scale) -> dict[str, tuple[float, float]]:
    return {"rate": (-0.02, 0.02)}  # per s: beyond, the thrust would halve within 25 s of flight


EFFECT = Effect(
    "thrust_fade", 106, "vehicle", "every rotor's thrust fades linearly in time: × (1 − rate t)", fmu_enabled=None,
    params=(Param("rate", 0.0, "1/s", "thrust lost per second, as a fraction of the rotors' force", -1.0, 1.0),),
    candidates=(Candidate("thrust_fade", ("rate",), ("rate",), linear=True, fit=_fit, smooth=True,
                          physical=_physical, drift=True,
                          hints=(("mass_error", "fly longer, and climb at the end as at the start: a fade grows "
                                                "with time, a mass error does not"),)),),
)
