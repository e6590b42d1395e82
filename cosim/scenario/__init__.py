"""Scenario files (what to fly, where, with which controllers and events) and reference trajectories.

``load_scenario(path)`` gives a frozen, fully checked :class:`Scenario` or raises
:class:`~cosim.config.errors.ConfigError`; :mod:`cosim.scenario.reference` turns its ``[reference]`` into a
fast ``Reference.at(t)`` for the master loop. The file format is documented in :mod:`cosim.scenario.schema`.
"""

from cosim.scenario.controllers import ControllerSpec
from cosim.scenario.events import Event, SetEffectEvent, SetReferenceEvent, StopEvent, SwapEvent
from cosim.scenario.loading import load_scenario, scenario_from_dict
from cosim.scenario.reference import (
    Circle,
    Hover,
    Lemniscate,
    Reference,
    ReferenceSample,
    Transition,
    Waypoints,
    build_reference,
    minimum_jerk,
    switch_reference,
)
from cosim.scenario.reference_specs import CircleSpec, HoverSpec, LemniscateSpec, ReferenceSpec, WaypointsSpec
from cosim.scenario.schema import Initial, Scenario
from cosim.scenario.timing import Timing

__all__ = [
    "Circle",
    "CircleSpec",
    "ControllerSpec",
    "Event",
    "Hover",
    "HoverSpec",
    "Initial",
    "Lemniscate",
    "LemniscateSpec",
    "Reference",
    "ReferenceSample",
    "ReferenceSpec",
    "Scenario",
    "SetEffectEvent",
    "SetReferenceEvent",
    "StopEvent",
    "SwapEvent",
    "Timing",
    "Transition",
    "Waypoints",
    "WaypointsSpec",
    "build_reference",
    "load_scenario",
    "minimum_jerk",
    "scenario_from_dict",
    "switch_reference",
]
