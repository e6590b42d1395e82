"""The multirotor's CasADi model stepped in-process (cosim/fmu/casadi_stepper.py's stepper) as a Plant.

No compiled FMU: for checking the FMU against its model in a closed loop, and for platforms without a C
compiler. Tens of µs per step; parameters are fixed once built.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from cosim.fmu.casadi_stepper import ReferencePlant
from cosim.physics.plant import EFFECTS, OUTPUT_NAMES, WRENCH_NAMES
from cosim.plant.protocol import PlantEvent


class CasadiPlant:
    """:class:`ReferencePlant` behind the Plant protocol, recording what the multirotor FMU records."""

    def __init__(self, values: Mapping[str, float | int | bool], n_rotors: int) -> None:
        self.ref = ReferencePlant(values)
        index = {name: k for k, name in enumerate(OUTPUT_NAMES)}
        gamma = [index[f"gamma{i}"] for i in range(1, n_rotors + 1)]
        wrenches = [index[f"{e}.{w}"] for e in EFFECTS for w in WRENCH_NAMES]
        self._record = np.array(gamma + wrenches, dtype=np.intp)
        self._true = index["true_px"]
        self.record_columns = [f"gamma{i}" for i in range(1, n_rotors + 1)] + [
            f"{e}_{w}" for e in EFFECTS for w in WRENCH_NAMES]

    def measured(self) -> np.ndarray:
        return np.array(self.ref.measured[:13], dtype=float)

    def true_state(self) -> np.ndarray:
        return np.array(self.ref.outputs[self._true : self._true + 13], dtype=float)

    def record(self) -> np.ndarray:
        return np.asarray(self.ref.outputs, dtype=float)[self._record]

    def step(self, commands: np.ndarray, step_size: float) -> None:
        self.ref.step(np.asarray(commands, dtype=float), step_size)

    def events(self) -> list[PlantEvent]:
        return []

    def configure(self, values: Mapping[str, float | int | bool]) -> None:
        if values:
            raise NotImplementedError("the CasADi reference plant takes its parameters once, when built")

    def close(self) -> None:
        pass
