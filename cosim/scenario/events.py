"""The ``[[events]]`` tables of a scenario: timed changes, a tagged union on ``action``.

A new event kind is a model here, a member of :data:`Event`, and a manipulator in
:mod:`cosim.master.manipulators` (which also names the kind it is logged under, :mod:`cosim.log.events`).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field, field_validator

from cosim.config.effects import Effects
from cosim.config.loading import FiniteFloat
from cosim.scenario.fields import FORBID, MAX_DURATION, StrictStr, Time
from cosim.scenario.reference_specs import ReferenceSpec

__all__ = ["EVENT_ACTIONS", "EVENT_MODELS", "MAX_EVENTS", "Event", "ScenarioEvent", "SetEffectEvent",
           "SetReferenceEvent", "StopEvent", "SwapEvent", "action_of"]

MAX_EVENTS = 100_000


class _EventBase(BaseModel):
    model_config = FORBID

    #: Simulation time, s; 0 <= at <= duration.
    at: Time


class SetEffectEvent(_EventBase):
    """Change some parameters (or the switch) of one effect section, keeping the others as they are then."""

    action: Literal["set_effect"]
    effect: StrictStr
    #: After validation: the validated values of exactly the keys given (merged onto the current section).
    params: Annotated[dict[str, Any], Field(min_length=1)]

    @field_validator("effect")
    @classmethod
    def _known_effect(cls, v: str) -> str:
        if v not in Effects.model_fields:
            raise ValueError(f"unknown effect {v!r} (known: {', '.join(Effects.model_fields)})")
        return v

    def apply(self, effects: Effects) -> Effects:
        """``effects`` with this event applied (raises pydantic's ValidationError if it does not fit them)."""
        section = getattr(effects, self.effect)
        merged = type(section).model_validate({**section.model_dump(), **self.params})
        return effects.model_copy(update={self.effect: merged})


class SwapEvent(_EventBase):
    """Make another controller the active one."""

    action: Literal["swap"]
    controller: StrictStr


class SetReferenceEvent(_EventBase):
    """Switch to a new reference, whose clock starts at ``at``, blended over ``transition`` s (0: a jump)."""

    action: Literal["set_reference"]
    reference: ReferenceSpec
    transition: Annotated[FiniteFloat, Field(ge=0.0, le=MAX_DURATION)] = 0.0


class StopEvent(_EventBase):
    """End the run before ``duration``; it ends ``completed``, as at ``duration``."""

    action: Literal["stop"]


ScenarioEvent = SetEffectEvent | SwapEvent | SetReferenceEvent | StopEvent
Event = Annotated[ScenarioEvent, Field(discriminator="action")]
#: Every scenario event model, in the order error messages list their tags.
EVENT_MODELS: tuple[type[_EventBase], ...] = (SetEffectEvent, SwapEvent, SetReferenceEvent, StopEvent)


def action_of(model: type[_EventBase]) -> str:
    """The ``action`` tag of an event model (its Literal's one value)."""
    (tag,) = model.model_fields["action"].annotation.__args__  # type: ignore[union-attr]
    return str(tag)


#: The tags of :data:`Event`, in the order error messages list them.
EVENT_ACTIONS = tuple(action_of(m) for m in EVENT_MODELS)
