"""What the kernel needs of a plant: the pose controllers see, the true pose, recorded extras, one step."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

import numpy as np


class Plant(Protocol):
    """One plant instance, already initialised at t = 0. Arrays returned are copies valid until the next step.

    ``record_columns`` names the extra tick-log columns :meth:`record` fills (rotor forces, effect wrenches...).
    """

    record_columns: list[str]

    def measured(self) -> np.ndarray:
        """The pose sent to controllers (13: p, q, v, w) at the current time."""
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

    def configure(self, values: Mapping[str, float | int | bool]) -> None:
        """Set (tunable) parameters by name."""
        ...

    def close(self) -> None: ...
