"""What a controller is to the co-simulation: the :class:`Controller` base and the :class:`Measurement` it steps.

Kept apart from the process runtime (:mod:`cosim.sdk.runtime`) so a controller class can be built and stepped in
any process (a test, a benchmark, an in-process fleet) without a bus.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from cosim.bus.messages import StateMsg
from cosim.config.vehicle import Vehicle


@dataclass
class Measurement:
    """What a controller sees each tick: the measured state (world p, v; body -> world q = (w, x, y, z); body
    rates w), the reference, the time budget of this tick and whether this controller's command is applied."""

    tick: int
    t: float
    p: np.ndarray
    q: np.ndarray
    v: np.ndarray
    w: np.ndarray
    ref_p: np.ndarray
    ref_v: np.ndarray
    ref_a: np.ndarray
    ref_yaw: float
    budget_s: float
    active: bool
    #: The rotor forces applied over the last period (None: not sent, e.g. an older master or a test).
    applied: np.ndarray | None = None

    @classmethod
    def from_state(cls, msg: StateMsg, name: str) -> Measurement:
        """Unpack a state message (views into its arrays, no copies) for controller ``name``."""
        x, r = msg.pose, msg.reference
        return cls(msg.tick, msg.t, x[0:3], x[3:7], x[7:10], x[10:13], r[0:3], r[3:6], r[6:9], float(r[9]),
                   msg.budget_s, msg.active == name, msg.applied if msg.applied.size else None)


@dataclass(frozen=True)
class ModelFileRef:
    """A model file a controller's ``params`` name: ``params[field]`` is ``path``; ``check(path, vehicle)`` loads
    and validates it without building the controller, raising ConfigError naming the file on any problem."""

    field: str
    path: Path
    check: Callable[[Path, Vehicle], object]


class Controller(ABC):
    """Base of every controller process. ``step`` returns the rotor forces (``vehicle.n_rotors``, N).

    After each step the runtime reads ``status`` (0 ok, 1 degraded / solver warning, 2 failed; reset to 0 before
    every step) and ``raw_payload``: if a step sets it to bytes, those bytes are published instead of the command
    (a hook for fault injection; see controllers/faulty.py). Constructor problems with ``params`` should raise
    :class:`ConfigError` naming the parameter, which the runtime prints as one line before exiting with code 2.
    """

    name: ClassVar[str] = "controller"

    def __init__(self, vehicle: Vehicle, period: float, params: dict[str, Any]) -> None:
        self.vehicle = vehicle
        self.period = period
        self.params = dict(params)
        self.status: int = 0
        self.raw_payload: bytes | None = None

    @classmethod
    def model_files(cls, params: dict[str, Any]) -> list[ModelFileRef]:
        """The model files ``params`` name (none by default): the master's preflight checks each before any
        process starts, so a missing or malformed one is one line naming the scenario field."""
        return []

    @abstractmethod
    def step(self, m: Measurement) -> np.ndarray:
        """Rotor forces (N) for this tick's measurement."""

