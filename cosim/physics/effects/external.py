"""An external wrench fed in by the co-simulation (the FMU's ``ext.*`` inputs: contact, a tether, a test)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from cosim.physics.effects import Effect, EffectContext


def _term(ctx: EffectContext, v: Mapping[str, Any]) -> Any:
    return ctx.external


EFFECT = Effect("external", 85, "input", "external wrench input, body frame, about the declared origin",
                term=_term, fmu_enabled=None, deterministic=False)
