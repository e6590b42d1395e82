"""Manipulators: everything that changes a run between ticks (libcosim's ``manipulator``).

Scenario events, one small class per kind naming its schema and the kind it is logged under (a new kind is a
schema in :mod:`cosim.scenario.events`, a class here and its entry in :func:`scenario_manipulators`), and the
operator's requests that arrive through the fleet (``cosim swap``, stop). Each applies at the start of a tick,
before the state is published, so a change at t is what tick k = t / h already sees.
"""

from __future__ import annotations

from typing import Any, ClassVar

from cosim.log.events import EventKind
from cosim.master.fleet import ControllerFleet, RunError
from cosim.master.state import RunState
from cosim.plant.build import PlantEffects
from cosim.plant.protocol import Plant
from cosim.scenario import events
from cosim.scenario.reference import switch_reference


class ScenarioManipulator:
    """One scenario event kind's manipulator: the schema it applies (``[[events]]`` ``action``), the kind it is
    logged under, and the change itself."""

    schema: ClassVar[type[Any]]
    logged: ClassVar[EventKind]

    def __call__(self, ev: Any, run: RunState, plant: Plant, t: float) -> None:
        raise NotImplementedError


class SwapEvent(ScenarioManipulator):
    schema = events.SwapEvent
    logged = EventKind.SWAP

    def __call__(self, ev: Any, run: RunState, plant: Plant, t: float) -> None:
        run.roles.swap(ev.controller, source="event")  # Roles.swap logs it (also for operator swaps)


class SetEffectEvent(ScenarioManipulator):
    """Changes an effect's parameters; only the FMU parameters that differ are set."""

    schema = events.SetEffectEvent
    logged = EventKind.SET_EFFECT

    def __init__(self, effects: PlantEffects) -> None:
        self.effects = effects

    def __call__(self, ev: Any, run: RunState, plant: Plant, t: float) -> None:
        assert self.effects.effects is not None
        self.effects.change(plant, ev.apply(self.effects.effects))
        run.event(self.logged, tick=run.tick, t=t, effect=ev.effect, params=ev.params)


class SetReferenceEvent(ScenarioManipulator):
    schema = events.SetReferenceEvent
    logged = EventKind.SET_REFERENCE

    def __call__(self, ev: Any, run: RunState, plant: Plant, t: float) -> None:
        run.reference = switch_reference(run.reference, ev.reference, t, ev.transition)
        run.event(self.logged, tick=run.tick, t=t, reference=ev.reference.model_dump(), transition=ev.transition)


class StopEvent(ScenarioManipulator):
    """The scenario's own end: the run is complete at this time (status ``completed``)."""

    schema = events.StopEvent
    logged = EventKind.STOP

    def __call__(self, ev: Any, run: RunState, plant: Plant, t: float) -> None:
        run.end("completed", f"stop event at {ev.at} s")
        run.event(self.logged, tick=run.tick, t=t)


def scenario_manipulators(effects: PlantEffects) -> dict[str, ScenarioManipulator]:
    """Every scenario event kind's manipulator, by its schema's ``action`` tag."""
    made: list[ScenarioManipulator] = [SwapEvent(), SetEffectEvent(effects), SetReferenceEvent(), StopEvent()]
    return {events.action_of(m.schema): m for m in made}


class ScenarioEvents:
    """The scenario's timed events, due at ``at`` ≤ t, each handed to its kind's manipulator."""

    def __init__(self, pending: list[Any], effects: PlantEffects) -> None:
        self.pending = sorted(pending, key=lambda e: e.at)
        self.kinds = scenario_manipulators(effects)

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
        run.event(EventKind.HOLD_INPUTS, tick=run.tick, t=t, inputs=self.values)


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
