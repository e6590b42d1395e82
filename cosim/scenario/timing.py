"""The ``[timing]`` and ``[safety]`` tables of a scenario: the master's clock, and when it ends a run as lost."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, Field, model_validator

from cosim.config.errors import LocatedValueError
from cosim.config.loading import FiniteFloat
from cosim.scenario.fields import FORBID, StrictStr

__all__ = ["Safety", "Timing"]


class Timing(BaseModel):
    """When the master publishes, how long it waits for commands, and what it applies when they are late."""

    model_config = FORBID

    period: Annotated[FiniteFloat, Field(gt=0.0, le=1.0)] = 0.004
    #: Filled with ``period`` when not given.
    deadline: Annotated[FiniteFloat, Field(gt=0.0)] | None = None
    mode: Literal["lockstep", "realtime"] = "lockstep"
    overrun_policy: Literal["hold", "fallback"] = "hold"
    fallback: StrictStr | None = None
    lockstep_timeout: Annotated[FiniteFloat, Field(gt=0.0, le=3600.0)] = 2.0
    #: "zenoh": controller processes over the bus; "inprocess": the same classes stepped in the master (lockstep).
    fleet: Literal["zenoh", "inprocess"] = "zenoh"

    @model_validator(mode="after")
    def _consistent(self) -> Timing:
        if self.deadline is None:
            object.__setattr__(self, "deadline", self.period)  # frozen: fill the default once, here
        elif not self.deadline <= 10.0 * self.period:
            raise LocatedValueError(
                ("deadline",), f"deadline ({self.deadline!r} s) must be at most 10 periods ({10 * self.period:g} s)"
            )
        if self.overrun_policy == "fallback" and self.fallback is None:
            raise LocatedValueError(("fallback",), "overrun_policy = 'fallback' needs fallback = '<controller name>'")
        if self.overrun_policy != "fallback" and self.fallback is not None:
            raise LocatedValueError(("fallback",), "fallback is only used with overrun_policy = 'fallback'")
        return self


class Safety(BaseModel):
    """When the master ends a run as lost. A controller that has taken the vehicle this far from its reference
    would have crashed in a confined space; flying on only fills the log with a simulation of the impossible
    (a GP-NMPC with a bad model once ran to a 32 km RMS error in a run that ended "completed")."""

    model_config = FORBID

    #: m, ‖true position − reference‖; None: never end a run for it.
    max_position_error: Annotated[FiniteFloat, Field(gt=0.0)] | None = 1.0
