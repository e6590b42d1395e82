"""What the kernel needs of a plant: the pose controllers see, the true pose, recorded extras, one step, the
events that step raised and the error a failing FMI call raises.

The rest of the package (the FMI binding, mapping files, the mapped plant) is the importer's own: outside
``cosim.plant`` a plant is built by ``build.build_plant`` and used through this protocol.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

import numpy as np

#: The state message's pose, in wire order (cosim/bus/messages.py): position, quaternion (w first), velocity,
#: body rates. Entries a mapping leaves out take these values (identity attitude, zero otherwise).
POSE_NAMES = ["px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz"]
POSE_DEFAULTS = {name: (1.0 if name == "qw" else 0.0) for name in POSE_NAMES}

_STATUS = ["ok", "warning", "discard", "error", "fatal", "pending"]


class FmuError(RuntimeError):
    """An FMI call returned an error; ``messages`` holds what the FMU logged."""

    def __init__(self, call: str, status: int, messages: list[str]) -> None:
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        detail = "; ".join(messages[-3:]) if messages else "no message logged"
        super().__init__(f"{call} returned {label}: {detail}")
        self.call, self.status, self.messages = call, status, messages


class PlantEventKind(StrEnum):
    """What a step can report besides its outputs: FMI 3's ``fmi3DoStep`` flags (FMI 2 has none)."""

    EVENT_HANDLING_NEEDED = "event_handling_needed"
    TERMINATE = "terminate"
    EARLY_RETURN = "early_return"


@dataclass(frozen=True)
class PlantEvent:
    """One event of the last step, at simulation time ``t`` (s)."""

    kind: PlantEventKind
    t: float


class Plant(Protocol):
    """One plant instance, already initialised at t = 0. Arrays returned are copies valid until the next step.

    ``record_columns`` names the extra tick-log columns :meth:`record` fills (rotor forces, effect wrenches...).
    """

    record_columns: list[str]

    def measured(self) -> np.ndarray:
        """The pose sent to controllers (13, :data:`POSE_NAMES`) at the current time."""
        ...

    def true_state(self) -> np.ndarray:
        """The true pose (13) at the current time."""
        ...

    def record(self) -> np.ndarray:
        """Values of ``record_columns`` at the current time."""
        ...

    def step(self, commands: np.ndarray, step_size: float) -> None:
        """Apply the rotor commands over one communication step."""
        ...

    def events(self) -> list[PlantEvent]:
        """Events the last step raised, in time order (the multirotor FMU raises none)."""
        ...

    def configure(self, values: Mapping[str, float | int | bool]) -> None:
        """Set (tunable) parameters by name."""
        ...

    def close(self) -> None: ...
