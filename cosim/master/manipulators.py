"""Manipulators: everything that changes a run between ticks (libcosim's ``manipulator``).

Scenario events, one small class per kind (``EVENT_KINDS``; a new kind is one class and one entry), and the
operator's requests that arrive through the fleet (``cosim swap``, stop). Each applies at the start of a tick,
before the state is published, so a change at t is what tick k = t / h already sees.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from cosim.master.fleet import ControllerFleet, RunError
from cosim.master.state import RunState
from cosim.plant.build import PlantEffects
from cosim.plant.protocol import Plant
from cosim.scenario.reference import switch_reference

#: One scenario event kind: applies the event (its schema object) to the run.
EventKind = Callable[[Any, RunState, Plant, float], None]


class SwapEvent:
    def __call__(self, ev: Any, run: RunState, plant: Plant, t: float) -> None:
        run.roles.swap(ev.controller, source="event")


class SetEffectEvent:
    """Changes an effect's parameters; only the FMU parameters that differ are set."""

    def __init__(self, effects: PlantEffects) -> None:
        self.effects = effects

    def __call__(self, ev: Any, run: RunState, plant: Plant, t: float) -> None:
        assert self.effects.effects is not None
        self.effects.change(plant, ev.apply(self.effects.effects))
        run.event("set_effect", tick=run.tick, t=t, effect=ev.effect, params=ev.params)


class SetReferenceEvent:
    def __call__(self, ev: Any, run: RunState, plant: Plant, t: float) -> None:
        run.reference = switch_reference(run.reference, ev.reference, t, ev.transition)
        run.event("set_reference", tick=run.tick, t=t, reference=ev.reference.model_dump(),
                  transition=ev.transition)


class StopEvent:
    """The scenario's own end: the run is complete at this time."""

    def __call__(self, ev: Any, run: RunState, plant: Plant, t: float) -> None:
        run.end("completed", f"stop event at {ev.at} s")
        run.event("stop", tick=run.tick, t=t)


class ScenarioEvents:
    """The scenario's timed events, due at ``at`` ≤ t, each handed to its kind's manipulator."""

    def __init__(self, events: list[Any], effects: PlantEffects) -> None:
        self.pending = sorted(events, key=lambda e: e.at)
        self.kinds: dict[str, EventKind] = {"swap": SwapEvent(), "set_effect": SetEffectEvent(effects),
                                            "set_reference": SetReferenceEvent(), "stop": StopEvent()}

    def apply(self, run: RunState, plant: Plant, t: float) -> None:
        while self.pending and self.pending[0].at <= t + 1e-9:
            ev = self.pending.pop(0)
            self.kinds[ev.action](ev, run, plant, t)


class HoldInputs:
    """Holds named plant inputs from ``at`` on (an external wrench ``ext.fx``... from t0 for a test or tool):
    a disturbance that no scenario effect models, applied through the FMU's own inputs."""

    def __init__(self, values: dict[str, float], at: float = 0.0) -> None:
        self.values, self.at, self.done = dict(values), at, False

    def apply(self, run: RunState, plant: Plant, t: float) -> None:
        if self.done or t < self.at - 1e-9:
            return
        set_inputs = getattr(plant, "set_inputs", None)
        if set_inputs is None:
            raise RunError(f"{type(plant).__name__} takes no inputs besides the rotor commands", "invalid_input")
        try:
            set_inputs(self.values)
        except KeyError as exc:
            raise RunError(str(exc.args[0]), "invalid_input") from None
        self.done = True
        run.event("hold_inputs", tick=run.tick, t=t, inputs=self.values)


def external_wrench(wrench: Any, at: float = 0.0) -> HoldInputs:
    """The multirotor FMU's external [F; τ] input (N, N m; body frame, about the declared origin) from ``at``."""
    names = ("ext.fx", "ext.fy", "ext.fz", "ext.tx", "ext.ty", "ext.tz")
    return HoldInputs({n: float(w) for n, w in zip(names, wrench, strict=True)}, at)


class FleetRequests:
    """Presence changes and operator requests from the fleet: swap to a named controller, stop the run."""

    def __init__(self, fleet: ControllerFleet) -> None:
        self.fleet = fleet

    def apply(self, run: RunState, plant: Plant, t: float) -> None:
        for action, controller in self.fleet.poll(run):
            if action == "swap":
                run.roles.swap(controller, source="command")
            elif action == "stop_run":
                run.end("stopped", "stop requested")
