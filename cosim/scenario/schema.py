"""Scenario files: one TOML document saying what to fly, where, under which effects and controllers.

A scenario names a vehicle file and an environment file (paths relative to the scenario file itself), the
effect settings (``[effects]``, exactly :class:`cosim.config.effects.Effects`), the control timing, a
reference trajectory, the controller processes and timed events. :func:`load_scenario` validates all of it,
loads and checks the two referenced files, and returns a frozen :class:`Scenario`; every problem, however the
input is broken, is a :class:`~cosim.config.errors.ConfigError` ``<scenario file>: <field path>: <message>``.

Format (SI units; times in s, positions in m, world frame z up, yaw in rad)::

    name = "wall_hover"               # [A-Za-z0-9_.-]{1,64}; the run id is derived from it
    description = "..."               # optional
    duration = 20.0                   # s, 0 < duration <= 86400
    seed = 1                          # integer, 0 <= seed < 2**31 (turbulence and sensor noise)
    vehicle = "vehicles/fiberthex.toml"        # relative to this file (or absolute)
    environment = "environments/wall.toml"
    plant_vehicle = "vehicles/heavy.toml"      # optional: the plant's true vehicle (default: vehicle), same rotors

    [timing]                          # every key optional
    period = 0.004                    # s, control period, 0 < period <= 1
    deadline = 0.004                  # s after the state is published, 0 < deadline <= 10 period (default: period)
    mode = "lockstep"                 # "lockstep" | "realtime" (the CLI may override)
    overrun_policy = "hold"           # "hold": re-apply the last applied command | "fallback"
    fallback = "pid"                  # iff overrun_policy = "fallback": a standby controller's name
    lockstep_timeout = 2.0            # s, 0 < t <= 3600: lockstep waits this long, then the controller is dead

    [safety]                          # optional
    max_position_error = 1.0          # m > 0 (default 1.0): beyond it the run ends "diverged", recorded up to there

    [effects]                         # cosim.config.effects.Effects, e.g. wall = { enabled = true }

    [reference]                       # a tagged union on kind:
    kind = "hover"                    #   hover:      position, yaw = 0
                                      #   waypoints:  points = [[x, y, z], ...] (1..10000), segment_time > 0, yaw = 0
                                      #   circle:     center, radius > 0, period > 0, yaw = 0, face_velocity = false
                                      #   lemniscate: center, a > 0, period > 0, yaw = 0
    position = [1.15, 0.0, 1.0]

    [initial]                         # optional; each key defaults to the reference at t = 0
    position = [1.15, 0.0, 1.0]
    yaw = 0.0

    [[controllers]]                   # 1..16 of them
    name = "pid"                      # [A-Za-z0-9_.-]{1,64}, not "master", unique (a Zenoh key chunk)
    module = "controllers.geometric"  # `python -m <module>`, or a file "path/ctrl.py" (relative to this file)
    active = true                     # exactly one controller is active at the start
    params = { position_frequency = 3.0 }   # free-form, JSON-serialisable (finite numbers, no dates)
    attach = false                    # true: do not start it, wait for a running controller of that name

    [[events]]                        # optional, 0 <= at <= duration
    at = 10.0
    action = "set_effect"             # set_effect: effect = "<Effects section>", params = { ... } (>= 1 key)
                                      # swap:          controller = "<name>"
                                      # set_reference: reference = { kind = ..., ... }, transition = 0.0 (s, >= 0)
                                      # stop

Decisions beyond the bare format:

- Extra keys are rejected everywhere (the error names the key); numbers must be finite; TOML strings and
  booleans are never coerced into numbers (``[effects]`` keeps the lax typing of its own model).
- The trajectories are defined in :mod:`cosim.scenario.reference`: waypoints are rest-to-rest minimum-jerk
  segments along straight lines, ``segment_time`` each, holding the last point; the circle runs
  counter-clockwise seen from above from ``center + (radius, 0, 0)``; the lemniscate is Gerono's,
  ``x = a sin θ, y = (a/2) sin 2θ`` (``a`` the half-width), starting at the centre.
- ``events`` are stored sorted by ``at`` (stable: ties keep file order); errors name the index *in the file*.
- ``set_effect`` params are merged onto the section as it is at that moment (after earlier events) and the
  result is validated against the section's model; the stored ``params`` are the validated values (so
  ``section.model_copy(update=params)`` is safe) and :meth:`Scenario.effects_after` gives the whole state.
- Positions — ``reference``, ``initial`` and every ``set_reference`` — must lie strictly inside the room:
  above the floor plane, below the ceiling, on the inner side of every wall, ``(p − point)·normal > 0``. For
  waypoints every point is checked (segments are straight, the room convex); for a circle its extreme points;
  for a lemniscate 4096 samples of the curve. Blends between two inside references stay inside.
- A reference no multirotor can fly is rejected as a likely unit mistake: peak acceleration above 1000 m/s²
  (circle r ω², lemniscate √5 a ω², waypoints 10/√3 · longest segment / segment_time²); a ``set_reference``
  transition is 0 (a jump) or at least one control period.
- Controller ``params`` must survive JSON (the master passes them as ``--params <json>``): finite floats,
  64-bit integers, strings, booleans, arrays and tables; no dates or times. ``module`` is required even with
  ``attach = true`` (it documents what runs there); a package needs a ``__main__``.
- Per-rotor lists (``rotor_loss.efficiency``, ``force_offset.offsets``) may not be longer than the vehicle's
  rotor count, and each value must be in the plant's range (efficiency 0..2, offsets −100..100 N).
- ``timing.deadline`` and ``initial`` are filled in after validation: a loaded scenario always has a deadline,
  an initial position and an initial yaw. The fallback controller must be a known controller other than the
  one active at the start.
- ``plant_vehicle`` is the truth the plant flies when it differs from the declared ``vehicle`` (e.g. a
  heavier airframe); controllers always get ``vehicle``. It must have the same number of rotors.
- The loaded vehicle and environment live in private attributes of the frozen :class:`Scenario`
  (``vehicle_model``, ``environment_model``); a Scenario built by plain ``Scenario.model_validate`` has none and
  raises on access — use :func:`load_scenario` or :func:`scenario_from_dict`.
- :meth:`Scenario.with_overrides` (the CLI's ``--duration``/``--mode``) re-validates; events later than a
  shortened duration are dropped, as they would never fire.
"""

from __future__ import annotations

import importlib.util
import math
import os
import re
from collections.abc import Mapping
from datetime import date, datetime, time
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, TypeVar

import numpy as np
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PrivateAttr,
    SerializerFunctionWrapHandler,
    Strict,
    ValidationError,
    field_validator,
    model_serializer,
    model_validator,
)

from cosim.config.effects import Effects
from cosim.config.environment import Environment, load_environment
from cosim.config.errors import (
    ConfigError,
    LocatedValueError,
    first_errors,
    format_loc,
    format_validation_error,
    unknown_key_message,
    valid_keys,
)
from cosim.config.loading import FiniteFloat, Vec3, load_toml
from cosim.config.vehicle import Vehicle, load_vehicle
from cosim.physics import registry
from cosim.physics.params import PARAM_INDEX, PARAMS
from cosim.scenario.reference import (
    Circle,
    Hover,
    Lemniscate,
    Reference,
    Waypoints,
)

__all__ = [
    "MAX_CONTROLLERS",
    "MAX_DURATION",
    "CircleSpec",
    "ControllerSpec",
    "Event",
    "HoverSpec",
    "Initial",
    "LemniscateSpec",
    "ReferenceSpec",
    "Scenario",
    "SetEffectEvent",
    "SetReferenceEvent",
    "StopEvent",
    "SwapEvent",
    "Timing",
    "WaypointsSpec",
    "load_scenario",
    "scenario_from_dict",
]

#: Longest scenario, s (one day).
MAX_DURATION = 86400.0
MAX_CONTROLLERS = 16
MAX_WAYPOINTS = 10_000
MAX_EVENTS = 100_000
#: Scenario and controller names: one Zenoh key chunk (the same rule as ``cosim.bus.keys.NAME_PATTERN``).
NAME_PATTERN = re.compile(r"[A-Za-z0-9_.-]{1,64}")
#: A dotted module path of identifiers (what ``python -m`` accepts).
MODULE_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*")
#: The master's own liveliness name on the bus; no controller may take it.
RESERVED_CONTROLLER_NAMES = frozenset({"master"})
#: Peak reference acceleration beyond which a trajectory is surely a unit mistake (about 100 g), m/s².
MAX_REFERENCE_ACCELERATION = 1000.0
#: Samples of a lemniscate checked against the room's surfaces.
_CURVE_SAMPLES = 4096

StrictBool = Annotated[bool, Strict()]
StrictStr = Annotated[str, Strict()]
Time = Annotated[FiniteFloat, Field(ge=0.0, le=MAX_DURATION)]
PositiveTime = Annotated[FiniteFloat, Field(gt=0.0, le=MAX_DURATION)]
Positive = Annotated[FiniteFloat, Field(gt=0.0)]

_T = TypeVar("_T")


def _array(what: str, lo: int, hi: int) -> BeforeValidator:
    """An array-length pre-check: a length error alone, not one more after every bad item ("too_short")."""

    def check(v: Any) -> Any:
        if not isinstance(v, list | tuple):
            raise ValueError(f"must be an array of {what}")
        if not lo <= len(v) <= hi:
            raise ValueError(f"needs {lo} to {hi} {what} (got {len(v)})")
        return v

    return BeforeValidator(check)


_FORBID = ConfigDict(extra="forbid", frozen=True)


def _check_name(v: str, what: str) -> str:
    if NAME_PATTERN.fullmatch(v) is None:
        raise ValueError(f"{what} must be 1 to 64 characters from A-Z a-z 0-9 _ . - (got {v!r})")
    return v


def _check_json(value: Any, loc: tuple[str | int, ...] = ()) -> None:
    """Raise LocatedValueError at the first value that JSON (and a controller's ``--params``) cannot carry."""
    if isinstance(value, bool | str):
        return
    if isinstance(value, int):
        if not -(2**63) <= value < 2**63:
            raise LocatedValueError(loc, f"integers must fit in 64 bits (got {value})")
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise LocatedValueError(loc, f"must be a finite number (got {value!r})")
        return
    if isinstance(value, datetime | date | time):
        raise LocatedValueError(loc, f"dates and times cannot be passed to a controller (got {value})")
    if isinstance(value, list | tuple):
        for i, item in enumerate(value):
            _check_json(item, (*loc, i))
        return
    if isinstance(value, dict):
        for key, item in value.items():
            _check_json(item, (*loc, str(key)))
        return
    raise LocatedValueError(loc, f"not a JSON value (got {type(value).__name__})")


# --- timing ------------------------------------------------------------------------------------------------


class Timing(BaseModel):
    """When the master publishes, how long it waits for commands, and what it applies when they are late."""

    model_config = _FORBID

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

    model_config = _FORBID

    #: m, ‖true position − reference‖; None: never end a run for it.
    max_position_error: Annotated[FiniteFloat, Field(gt=0.0)] | None = 1.0


# --- references --------------------------------------------------------------------------------------------


def _check_acceleration(peak: float, field: str, formula: str) -> None:
    """Reject trajectories no multirotor can fly (and infinite accelerations in the state messages)."""
    if not peak <= MAX_REFERENCE_ACCELERATION:
        raise LocatedValueError((field,), f"peak acceleration {formula} = {peak:.4g} m/s² is more than "
                                          f"{MAX_REFERENCE_ACCELERATION:g} m/s² (a unit mistake?)")


class _ReferenceBase(BaseModel):
    model_config = _FORBID

    yaw: FiniteFloat = 0.0

    def build(self, t0: float = 0.0) -> Reference:
        """The trajectory (``cosim.scenario.reference``), its clock starting at ``t0``."""
        raise NotImplementedError


class HoverSpec(_ReferenceBase):
    """Hold one point."""

    kind: Literal["hover"]
    position: Vec3

    def build(self, t0: float = 0.0) -> Reference:
        return Hover(self.position, self.yaw)


class WaypointsSpec(_ReferenceBase):
    """Rest-to-rest minimum-jerk segments between successive points, holding the last."""

    kind: Literal["waypoints"]
    points: Annotated[tuple[Vec3, ...], _array("points [x, y, z]", 1, MAX_WAYPOINTS)]
    segment_time: PositiveTime

    def build(self, t0: float = 0.0) -> Reference:
        return Waypoints(self.points, self.segment_time, self.yaw, t0)

    @model_validator(mode="after")
    def _flyable(self) -> WaypointsSpec:
        longest = max((math.dist(a, b) for a, b in zip(self.points[:-1], self.points[1:])), default=0.0)
        # Peak of the minimum-jerk acceleration: 10/√3 Δ/T² at τ = (3 − √3)/6.
        _check_acceleration(10.0 / math.sqrt(3.0) * longest / self.segment_time**2, "segment_time",
                            "10/√3 · longest segment / segment_time²")
        return self


class CircleSpec(_ReferenceBase):
    """A horizontal circle, counter-clockwise seen from above, from ``center + (radius, 0, 0)``."""

    kind: Literal["circle"]
    center: Vec3
    radius: Positive
    period: PositiveTime
    face_velocity: StrictBool = False

    def build(self, t0: float = 0.0) -> Reference:
        return Circle(self.center, self.radius, self.period, self.yaw, self.face_velocity, t0)

    @model_validator(mode="after")
    def _flyable(self) -> CircleSpec:
        _check_acceleration(self.radius * (2.0 * math.pi / self.period) ** 2, "period", "radius · (2π/period)²")
        return self


class LemniscateSpec(_ReferenceBase):
    """Gerono's figure eight x = a sin θ, y = (a/2) sin 2θ about ``center`` (``a`` the half-width)."""

    kind: Literal["lemniscate"]
    center: Vec3
    a: Positive
    period: PositiveTime

    def build(self, t0: float = 0.0) -> Reference:
        return Lemniscate(self.center, self.a, self.period, self.yaw, t0)

    @model_validator(mode="after")
    def _flyable(self) -> LemniscateSpec:
        _check_acceleration(math.sqrt(5.0) * self.a * (2.0 * math.pi / self.period) ** 2, "period",
                            "√5 · a · (2π/period)²")
        return self


ReferenceSpec = Annotated[HoverSpec | WaypointsSpec | CircleSpec | LemniscateSpec, Field(discriminator="kind")]
_REFERENCE_KINDS = ("hover", "waypoints", "circle", "lemniscate")


class Initial(BaseModel):
    """Initial pose of the declared origin (level, at rest); missing values are taken from the reference at 0."""

    model_config = _FORBID

    position: Vec3 | None = None
    yaw: FiniteFloat | None = None


# --- controllers ---------------------------------------------------------------------------------------------


class ControllerSpec(BaseModel):
    """One controller process; every one sees every state (shadow mode), only the active one flies."""

    model_config = _FORBID

    name: StrictStr
    module: StrictStr
    active: StrictBool = False
    params: dict[str, Any] = Field(default_factory=dict)
    attach: StrictBool = False

    @field_validator("name")
    @classmethod
    def _name_ok(cls, v: str) -> str:
        _check_name(v, "controller name")
        if v in RESERVED_CONTROLLER_NAMES:
            raise ValueError(f"controller name {v!r} is reserved for the master")
        return v

    @field_validator("module")
    @classmethod
    def _module_findable(cls, v: str) -> str:
        if v.endswith(".py"):  # a controller file, relative to the scenario file (checked when it is loaded)
            return v
        if MODULE_PATTERN.fullmatch(v) is None:
            raise ValueError("module must be a dotted module path such as 'controllers.geometric' or a controller "
                             f"file 'path/to/controller.py' (got {v!r})")
        try:  # find_spec imports the parent packages: any exception there means "cannot run it"
            spec = importlib.util.find_spec(v)
            package = spec is not None and spec.submodule_search_locations is not None
            main = importlib.util.find_spec(f"{v}.__main__") if package else spec
        except Exception as err:
            raise ValueError(f"module {v!r} cannot be imported ({type(err).__name__}: {err})") from None
        if spec is None:
            raise ValueError(f"module {v!r} not found (python -m {v} would fail)")
        if main is None:
            raise ValueError(f"module {v!r} is a package without __main__; name the module to run")
        return v

    @field_validator("params")
    @classmethod
    def _params_json(cls, v: dict[str, Any]) -> dict[str, Any]:
        _check_json(v)
        return v


# --- events --------------------------------------------------------------------------------------------------


class _EventBase(BaseModel):
    model_config = _FORBID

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
    """End the run (status ``stopped``) before ``duration``."""

    action: Literal["stop"]


Event = Annotated[SetEffectEvent | SwapEvent | SetReferenceEvent | StopEvent, Field(discriminator="action")]
_EVENT_ACTIONS = ("set_effect", "swap", "set_reference", "stop")


# --- the scenario --------------------------------------------------------------------------------------------


class Scenario(BaseModel):
    """A validated scenario. Fields are the file's (filled in and events sorted); loaded files are private.

    Obtain one from :func:`load_scenario` (or :func:`scenario_from_dict`), which also loads the vehicle and
    environment and checks the scenario against them.
    """

    model_config = _FORBID

    name: StrictStr
    description: StrictStr = ""
    duration: PositiveTime
    seed: Annotated[int, Strict(), Field(ge=0, lt=2**31)]
    #: As written in the file (relative to it); :attr:`vehicle_path` is the resolved absolute path.
    vehicle: StrictStr
    environment: StrictStr
    #: The plant's own vehicle file (None: the plant flies ``vehicle``); :attr:`plant_vehicle_model` loads it.
    plant_vehicle: StrictStr | None = None
    timing: Timing = Field(default_factory=Timing)
    safety: Safety = Field(default_factory=Safety)
    effects: Effects = Field(default_factory=Effects)
    reference: ReferenceSpec
    #: Always filled after validation (position and yaw from the reference at t = 0 where not given).
    initial: Initial = Field(default_factory=Initial)
    controllers: Annotated[tuple[ControllerSpec, ...], _array("[[controllers]] tables", 1, MAX_CONTROLLERS)]
    #: Sorted by ``at`` (ties in file order).
    events: Annotated[tuple[Event, ...], _array("[[events]] tables", 0, MAX_EVENTS)] = ()

    _path: Path | None = PrivateAttr(default=None)
    _vehicle_path: Path | None = PrivateAttr(default=None)
    _environment_path: Path | None = PrivateAttr(default=None)
    _vehicle: Vehicle | None = PrivateAttr(default=None)
    _environment: Environment | None = PrivateAttr(default=None)
    _plant_vehicle: Vehicle | None = PrivateAttr(default=None)
    _plant_vehicle_path: Path | None = PrivateAttr(default=None)
    _effects_after: tuple[Effects, ...] = PrivateAttr(default=())
    #: Index in the file of each (sorted) event, so that later errors name the event the user wrote.
    _file_order: tuple[int, ...] = PrivateAttr(default=())

    #: Keys :meth:`resolved` adds to the scenario's own fields.
    RESOLVED_EXTRA_KEYS: ClassVar[tuple[str, ...]] = ("path", "active_controller", "vehicle_model",
                                                      "environment_model")

    @field_validator("name")
    @classmethod
    def _name_ok(cls, v: str) -> str:
        return _check_name(v, "name")

    @field_validator("vehicle", "environment", "plant_vehicle")
    @classmethod
    def _path_given(cls, v: str | None) -> str | None:
        if v is not None and not v.strip():
            raise ValueError("must be the path of a file (relative to the scenario file)")
        return v

    @field_validator("controllers")
    @classmethod
    def _controllers_consistent(cls, v: tuple[ControllerSpec, ...]) -> tuple[ControllerSpec, ...]:
        seen: dict[str, int] = {}
        for i, c in enumerate(v):
            if c.name in seen:
                raise LocatedValueError((i, "name"), f"duplicate controller name {c.name!r} (also controllers"
                                                     f"[{seen[c.name]}])")
            seen[c.name] = i
        active = [i for i, c in enumerate(v) if c.active]
        if not active:
            raise ValueError("no controller has active = true (exactly one must)")
        if len(active) > 1:
            raise LocatedValueError((active[1], "active"), f"controllers[{active[0]}] {v[active[0]].name!r} is "
                                                           "already active (exactly one may be)")
        return v

    @model_serializer(mode="wrap")
    def _dump(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        """Without a ``plant_vehicle`` the document is as before the field existed (same sweep keys, manifests)."""
        out: dict[str, Any] = handler(self)
        if out.get("plant_vehicle", "") is None:
            del out["plant_vehicle"]
        return out

    @model_validator(mode="after")
    def _cross_checks(self) -> Scenario:
        names = [c.name for c in self.controllers]
        active = self.active_controller
        fallback = self.timing.fallback
        if fallback is not None and fallback not in names:
            raise LocatedValueError(("timing", "fallback"), f"unknown controller {fallback!r} (known: "
                                                            f"{', '.join(names)})")
        if fallback == active:
            raise LocatedValueError(("timing", "fallback"), f"the fallback must be a standby controller, not the "
                                                            f"active {active!r}")
        for i, ev in enumerate(self.events):
            if ev.at > self.duration:
                raise LocatedValueError(("events", i, "at"), f"event at {ev.at!r} s is after the end of the "
                                                             f"scenario (duration {self.duration!r} s)")
            if isinstance(ev, SetReferenceEvent) and 0 < ev.transition < self.timing.period:
                raise LocatedValueError(("events", i, "transition"), f"transition must be 0 (a jump) or at least "
                                                                     f"one control period ({self.timing.period:g} s)")
            if isinstance(ev, SwapEvent) and ev.controller not in names:
                raise LocatedValueError(("events", i, "controller"), f"unknown controller {ev.controller!r} "
                                                                     f"(known: {', '.join(names)})")
        order = sorted(range(len(self.events)), key=lambda i: self.events[i].at)  # stable: ties keep file order
        effects, timeline, events = self.effects, [], []
        for i in order:
            ev = self.events[i]
            if isinstance(ev, SetEffectEvent):
                try:
                    new = ev.apply(effects)
                except ValidationError as err:
                    first = err.errors()[0]
                    raise LocatedValueError(("events", i, "params", *first["loc"]),
                                            format_validation_error(None, err).message) from None
                section = getattr(new, ev.effect)
                ev = ev.model_copy(update={"params": {k: getattr(section, k) for k in ev.params}})
                effects = new
            timeline.append(effects)
            events.append(ev)
        object.__setattr__(self, "events", tuple(events))  # frozen: sorted and normalised once, here
        self._effects_after = tuple(timeline)
        self._file_order = tuple(order)
        start = self.reference.build(0.0).at(0.0)
        position = self.initial.position or (float(start.p[0]), float(start.p[1]), float(start.p[2]))
        yaw = self.initial.yaw if self.initial.yaw is not None else start.yaw
        object.__setattr__(self, "initial", Initial(position=position, yaw=yaw))
        return self

    # --- accessors -------------------------------------------------------------------------------------------

    @staticmethod
    def _loaded(value: _T | None, what: str) -> _T:
        if value is None:
            raise RuntimeError(f"{what} is only known for a scenario made by load_scenario / scenario_from_dict")
        return value

    @property
    def path(self) -> Path | None:
        """The scenario file as given (None for one built from a dict without a path)."""
        return self._path

    @property
    def vehicle_path(self) -> Path:
        """Absolute path of the vehicle file."""
        return self._loaded(self._vehicle_path, "vehicle_path")

    @property
    def environment_path(self) -> Path:
        """Absolute path of the environment file."""
        return self._loaded(self._environment_path, "environment_path")

    @property
    def vehicle_model(self) -> Vehicle:
        """The loaded vehicle file."""
        return self._loaded(self._vehicle, "vehicle_model")

    @property
    def plant_vehicle_path(self) -> Path | None:
        """Absolute path of the plant's own vehicle file (None: the plant flies the declared vehicle)."""
        return self._plant_vehicle_path

    @property
    def plant_vehicle_model(self) -> Vehicle:
        """The vehicle the plant flies: ``plant_vehicle`` where given, else the declared one."""
        return self._plant_vehicle or self.vehicle_model

    @property
    def environment_model(self) -> Environment:
        """The loaded environment file."""
        return self._loaded(self._environment, "environment_model")

    @property
    def active_controller(self) -> str:
        """Name of the controller active at the start."""
        return next(c.name for c in self.controllers if c.active)

    @property
    def initial_position(self) -> tuple[float, float, float]:
        """Initial position of the declared origin, m (world)."""
        assert self.initial.position is not None  # filled by validation
        return self.initial.position

    @property
    def initial_yaw(self) -> float:
        """Initial heading, rad."""
        assert self.initial.yaw is not None  # filled by validation
        return self.initial.yaw

    def controller(self, name: str) -> ControllerSpec:
        """The controller called ``name`` (KeyError if there is none)."""
        for c in self.controllers:
            if c.name == name:
                return c
        raise KeyError(name)

    def effects_after(self, index: int) -> Effects:
        """The effect settings once ``events[index]`` (and every event before it) has been applied."""
        return self._effects_after[index]

    def build_reference(self) -> Reference:
        """The reference trajectory at the start of the run (clock at t = 0)."""
        return self.reference.build(0.0)

    def resolved(self) -> dict[str, Any]:
        """The whole scenario as JSON-ready data for the run manifest: fields, absolute paths, file contents.

        Without :attr:`RESOLVED_EXTRA_KEYS` it is again a valid scenario document (with absolute paths).
        """
        out = self.model_dump(mode="json")
        out["vehicle"] = str(self.vehicle_path)
        out["environment"] = str(self.environment_path)
        if self.plant_vehicle_path is not None:
            out["plant_vehicle"] = str(self.plant_vehicle_path)
        out["path"] = str(Path(os.path.abspath(self._path))) if self._path is not None else None
        out["active_controller"] = self.active_controller
        out["vehicle_model"] = self.vehicle_model.model_dump(mode="json")
        out["environment_model"] = self.environment_model.model_dump(mode="json")
        return out

    def with_overrides(self, duration: float | None = None, mode: str | None = None) -> Scenario:
        """A copy with the CLI's ``--duration`` / ``--mode``; events after a shorter duration are dropped."""
        if duration is None and mode is None:
            return self
        data = self.model_dump()
        if duration is not None:
            data["duration"] = duration
            data["events"] = [e for e in data["events"] if not e["at"] > duration]
        if mode is not None:
            data["timing"]["mode"] = mode
        try:
            new = type(self).model_validate(data)
        except ValidationError as err:
            raise _condense(None, err, type(self)) from None
        new._adopt(self)
        return new

    def _adopt(self, other: Scenario) -> None:
        self._path, self._vehicle_path, self._environment_path = (other._path, other._vehicle_path,
                                                                  other._environment_path)
        self._vehicle, self._environment = other._vehicle, other._environment
        self._plant_vehicle, self._plant_vehicle_path = other._plant_vehicle, other._plant_vehicle_path


# --- loading -------------------------------------------------------------------------------------------------


class _Document(BaseModel):
    """Any TOML table: lets :func:`load_toml` do the reading and parsing, the scenario is validated after."""

    model_config = ConfigDict(extra="allow")


def _strip_tags(loc: tuple[str | int, ...]) -> tuple[str | int, ...]:
    """Drop the discriminator tags pydantic puts into the locations of tagged-union members.

    ``("reference", "circle", "radius")`` → ``("reference", "radius")``, and likewise for ``events[i]`` and the
    reference of a ``set_reference`` event; only these exact positions are touched.
    """
    out = list(loc)
    if len(out) >= 2 and out[0] == "reference" and out[1] in _REFERENCE_KINDS:
        del out[1]
    if len(out) >= 3 and out[0] == "events" and isinstance(out[1], int) and out[2] in _EVENT_ACTIONS:
        del out[2]
        if len(out) >= 4 and out[2] == "reference" and out[3] in _REFERENCE_KINDS:
            del out[3]
    return tuple(out)


def _condense(path: Path | None, err: ValidationError, model: type[BaseModel]) -> ConfigError:
    """Like :func:`format_validation_error`, with union tags out of the field path and tag errors at the tag."""
    condensed = format_validation_error(path, err, model)
    first = first_errors(err)[0]
    loc = tuple(first.get("loc", ()))
    raw_loc = loc
    cause = (first.get("ctx") or {}).get("error")
    if isinstance(cause, LocatedValueError):
        loc += cause.loc
    loc = _strip_tags(loc)
    message = condensed.message
    kind = first.get("type")
    if kind == "extra_forbidden" and loc:
        others = message[message.index(" (and "):] if " (and " in message else ""
        message = unknown_key_message(str(loc[-1]), format_loc(loc[:-1]), valid_keys(model, raw_loc[:-1])) + others
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        tag, choices = ("kind", _REFERENCE_KINDS) if loc[-1:] == ("reference",) else ("action", _EVENT_ACTIONS)
        loc += (tag,)
        others = message[message.index(" (and "):] if " (and " in message else ""
        got = (first.get("ctx") or {}).get("tag")
        what = f"unknown {tag} {got!r}" if kind == "union_tag_invalid" else f"missing {tag}"
        message = f"{what} (choose from: {', '.join(choices)})" + others
    return ConfigError(message, path=path, field=format_loc(loc))


def _outside(points: np.ndarray, environment: Environment) -> str | None:
    """Why the first of ``points`` (k, 3) not strictly inside the room is outside, or None if all are inside."""
    for surface in environment.surfaces():
        distance = (points - np.asarray(surface.point)) @ np.asarray(surface.normal)
        k = int(np.argmin(distance))
        if not distance[k] > 0:
            shown = ", ".join(f"{round(float(c), 6) + 0.0:g}" for c in points[k])  # no 6e-17, no -0
            if surface.label == "floor":
                where = f"not above the floor (z = {surface.point[2]:g})"
            elif surface.label == "ceiling":
                where = f"not below the ceiling (z = {surface.point[2]:g})"
            else:
                where = (f"not on the room side of {surface.label} (point {list(surface.point)}, "
                         f"normal {list(surface.normal)})")
            return f"[{shown}] is {where}: signed distance {float(distance[k]):.4g} m"
    return None


def _check_reference(spec: HoverSpec | WaypointsSpec | CircleSpec | LemniscateSpec, environment: Environment,
                     loc: tuple[str | int, ...], path: Path | None) -> None:
    """The whole reference must stay inside the room (a convex set: checking these points suffices)."""
    if isinstance(spec, WaypointsSpec):  # straight segments between the points: name the offending point
        for j, point in enumerate(spec.points):
            why = _outside(np.array([point]), environment)
            if why is not None:
                raise ConfigError(f"waypoint {why}", path=path, field=format_loc((*loc, "points", j)))
        return
    if isinstance(spec, HoverSpec):
        why = _outside(np.array([spec.position]), environment)
        if why is not None:
            raise ConfigError(f"position {why}", path=path, field=format_loc((*loc, "position")))
        return
    if isinstance(spec, CircleSpec):
        # The circle's point nearest a plane: the centre moved by r against the plane's horizontal normal.
        c = np.array(spec.center)
        pts = [c]
        for surface in environment.surfaces():
            n = np.array([surface.normal[0], surface.normal[1], 0.0])
            norm = float(np.linalg.norm(n))
            if norm > 0:
                pts.append(c - spec.radius * n / norm)
        points = np.array(pts)
    else:
        ref = spec.build(0.0)
        ts = np.linspace(0.0, spec.period, _CURVE_SAMPLES, endpoint=False)
        points = np.array([ref.at(float(t)).p for t in ts])
    why = _outside(points, environment)
    if why is not None:
        raise ConfigError(f"the {spec.kind} leaves the room: {why}", path=path, field=format_loc((*loc, "center")))


#: Per-rotor effect lists: (section, key, the plant parameter giving the range of each value).
_PER_ROTOR = tuple((e.name, p.key, p.fmu_name(e.name, i=1)) for e in registry.configurable() for p in e.params
                   if p.shape == "rotor")


def _check_rotor_list(values: list[float], n_rotors: int, param: str, loc: tuple[str | int, ...],
                      path: Path | None) -> None:
    """At most one value per rotor, each within the plant's range (the FMU would refuse it mid-run)."""
    if len(values) > n_rotors:
        raise ConfigError(f"{len(values)} values for a vehicle with {n_rotors} rotors", path=path,
                          field=format_loc(loc))
    spec = PARAMS[PARAM_INDEX[param]]
    lo = -math.inf if spec.min is None else spec.min
    hi = math.inf if spec.max is None else spec.max
    unit = f" {spec.unit}" if spec.unit and spec.unit != "1" else ""
    for i, value in enumerate(values):
        if not lo <= value <= hi:
            raise ConfigError(f"must be in [{lo:g}, {hi:g}]{unit} (got {value!r})", path=path,
                              field=format_loc((*loc, i)))


def _check_against_files(scenario: Scenario, vehicle: Vehicle, environment: Environment, path: Path | None) -> None:
    """The checks that need the vehicle and the room: rotor counts and positions inside the room."""
    n = vehicle.n_rotors
    for section, key, param in _PER_ROTOR:
        _check_rotor_list(getattr(getattr(scenario.effects, section), key), n, param, ("effects", section, key), path)
    _check_reference(scenario.reference, environment, ("reference",), path)
    why = _outside(np.array([scenario.initial_position]), environment)
    if why is not None:
        raise ConfigError(f"position {why}", path=path, field="initial.position")
    for i, ev in enumerate(scenario.events):
        where = ("events", scenario._file_order[i])
        if isinstance(ev, SetEffectEvent):
            for section, key, param in _PER_ROTOR:
                if ev.effect == section and key in ev.params:
                    _check_rotor_list(ev.params[key], n, param, (*where, "params", key), path)
        elif isinstance(ev, SetReferenceEvent):
            _check_reference(ev.reference, environment, (*where, "reference"), path)


def _with_controller_files(data: Mapping[str, Any], base: Path) -> dict[str, Any]:
    """``data`` with each controller file (a ``module`` ending in .py) made absolute, relative to ``base``."""
    out = dict(data)
    if isinstance(out.get("controllers"), list):
        out["controllers"] = [
            {**c, "module": os.path.abspath(base / c["module"])}
            if isinstance(c, dict) and isinstance(c.get("module"), str) and c["module"].endswith(".py") else c
            for c in out["controllers"]]
    return out


def scenario_from_dict(data: Mapping[str, Any], *, base_dir: str | Path, path: str | Path | None = None) -> Scenario:
    """Validate scenario data (e.g. a sweep's variant), loading its files relative to ``base_dir``.

    ``path`` is only used in error messages and :attr:`Scenario.path`.
    """
    where = Path(path) if path is not None else None
    try:
        scenario = Scenario.model_validate(_with_controller_files(data, Path(base_dir)))
    except ValidationError as err:
        raise _condense(where, err, Scenario) from None
    base = Path(base_dir)
    loaded: dict[str, Any] = {}
    fields = (("vehicle", load_vehicle), ("environment", load_environment),
              *((("plant_vehicle", load_vehicle),) if scenario.plant_vehicle is not None else ()))
    for field, loader in fields:
        file = base / getattr(scenario, field)
        try:
            loaded[field] = loader(file)
        except ConfigError as err:
            raise ConfigError(str(err), path=where, field=field) from None
        loaded[f"{field}_path"] = Path(os.path.abspath(file))
    _check_against_files(scenario, loaded["vehicle"], loaded["environment"], where)
    plant = loaded.get("plant_vehicle")
    if plant is not None and plant.n_rotors != loaded["vehicle"].n_rotors:
        raise ConfigError(f"{plant.n_rotors} rotors, the declared vehicle has {loaded['vehicle'].n_rotors}",
                          path=where, field="plant_vehicle")
    for i, c in enumerate(scenario.controllers):
        if c.module.endswith(".py") and not Path(c.module).is_file():
            raise ConfigError(f"controller file {c.module!r} not found", path=where, field=f"controllers[{i}].module")
    scenario._path = where
    scenario._vehicle_path, scenario._environment_path = loaded["vehicle_path"], loaded["environment_path"]
    scenario._vehicle, scenario._environment = loaded["vehicle"], loaded["environment"]
    scenario._plant_vehicle, scenario._plant_vehicle_path = plant, loaded.get("plant_vehicle_path")
    return scenario


def load_scenario(path: str | Path) -> Scenario:
    """Load, validate and check a scenario file and the files it names; any problem raises ConfigError."""
    p = Path(path)
    document = load_toml(p, _Document)
    return scenario_from_dict(document.model_extra or {}, base_dir=p.parent, path=p)
