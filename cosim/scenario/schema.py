"""Scenario files: one TOML document saying what to fly, where, under which effects and controllers.

A scenario names a vehicle file and an environment file (paths relative to the scenario file itself), the
effect settings (``[effects]``, exactly :class:`cosim.config.effects.Effects`), the control timing, a
reference trajectory, the controller processes and timed events. :func:`~cosim.scenario.loading.load_scenario`
validates all of it, loads and checks the two referenced files, and returns a frozen :class:`Scenario`; every
problem, however the input is broken, is a :class:`~cosim.config.errors.ConfigError`
``<scenario file>: <field path>: <message>``.

The models are split by table: :mod:`~cosim.scenario.timing` (``[timing]``, ``[safety]``),
:mod:`~cosim.scenario.reference_specs` (``[reference]``), :mod:`~cosim.scenario.controllers`,
:mod:`~cosim.scenario.events`; this module holds the whole :class:`Scenario`, :mod:`~cosim.scenario.loading`
reads the file and :mod:`~cosim.scenario.room` checks it against the vehicle and the room.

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
  raises on access — use :func:`~cosim.scenario.loading.load_scenario` or
  :func:`~cosim.scenario.loading.scenario_from_dict`.
- :meth:`Scenario.with_overrides` (the CLI's ``--duration``/``--mode``) re-validates; events later than a
  shortened duration are dropped, as they would never fire.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any, ClassVar, TypeVar

from pydantic import (
    BaseModel,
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
from cosim.config.environment import Environment
from cosim.config.errors import LocatedValueError, format_validation_error
from cosim.config.loading import FiniteFloat, Vec3
from cosim.config.vehicle import Vehicle
from cosim.scenario.controllers import MAX_CONTROLLERS, ControllerSpec
from cosim.scenario.errors import condense
from cosim.scenario.events import MAX_EVENTS, Event, SetEffectEvent, SetReferenceEvent, SwapEvent
from cosim.scenario.fields import FORBID, PositiveTime, StrictStr, array_length, check_name
from cosim.scenario.reference import Reference
from cosim.scenario.reference_specs import ReferenceSpec
from cosim.scenario.timing import Safety, Timing

__all__ = ["Initial", "Scenario"]

_T = TypeVar("_T")


class Initial(BaseModel):
    """Initial pose of the declared origin (level, at rest); missing values are taken from the reference at 0."""

    model_config = FORBID

    position: Vec3 | None = None
    yaw: FiniteFloat | None = None


class Scenario(BaseModel):
    """A validated scenario. Fields are the file's (filled in and events sorted); loaded files are private.

    Obtain one from :func:`~cosim.scenario.loading.load_scenario` (or ``scenario_from_dict``), which also loads
    the vehicle and environment and checks the scenario against them.
    """

    model_config = FORBID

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
    controllers: Annotated[tuple[ControllerSpec, ...], array_length("[[controllers]] tables", 1, MAX_CONTROLLERS)]
    #: Sorted by ``at`` (ties in file order).
    events: Annotated[tuple[Event, ...], array_length("[[events]] tables", 0, MAX_EVENTS)] = ()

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
        return check_name(v, "name")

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
            raise condense(None, err, type(self)) from None
        new._adopt(self)
        return new

    def _adopt(self, other: Scenario) -> None:
        self._path, self._vehicle_path, self._environment_path = (other._path, other._vehicle_path,
                                                                  other._environment_path)
        self._vehicle, self._environment = other._vehicle, other._environment
        self._plant_vehicle, self._plant_vehicle_path = other._plant_vehicle, other._plant_vehicle_path
