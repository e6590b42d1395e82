"""Any FMI 2.0 or FMI 3.0 co-simulation FMU as a :class:`~cosim.plant.protocol.Plant`, through
:class:`~cosim.plant.fmi.FmiInstance`'s fast path.

Inputs and outputs come from the model description; a :class:`~cosim.plant.mapping.PlantMapping` says which
form the pose, which take rotor commands and what else is recorded. Per tick: the commands are written into the
input array in place, one doStep, and the mapped outputs are read as slices where they are contiguous.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from cosim.plant.fmi import FmiInstance
from cosim.plant.mapping import ModelVariables, PlantMapping
from cosim.plant.protocol import POSE_DEFAULTS, POSE_NAMES, PlantEvent


class _Picker:
    """Reads named entries of the output array into a fixed-size vector (a slice when they are contiguous)."""

    def __init__(self, index: dict[str, int], names: list[str | None], defaults: list[float]) -> None:
        self.template = np.array(defaults, dtype=float)
        self.dst = np.array([i for i, n in enumerate(names) if n is not None], dtype=np.intp)
        self.src = np.array([index[n] for n in names if n is not None], dtype=np.intp)
        full = len(self.dst) == len(names)
        contiguous = full and len(self.src) > 0 and bool(np.all(np.diff(self.src) == 1))
        self.slice = slice(int(self.src[0]), int(self.src[-1]) + 1) if contiguous else None

    def __call__(self, y: np.ndarray) -> np.ndarray:
        if self.slice is not None:
            return y[self.slice].copy()
        out = self.template.copy()
        out[self.dst] = y[self.src]
        return out


class FmiPlant:
    """An FMI 2.0 or 3.0 FMU stepped through :class:`FmiInstance` with the interface named by ``mapping``."""

    def __init__(self, fmu: Path, variables: ModelVariables, mapping: PlantMapping) -> None:
        self.mapping = mapping
        inputs = list(mapping.rotor_inputs) + ([mapping.total_input] if mapping.total_input else [])
        # The FMU's other inputs (an external wrench...) are driven too, at their start values.
        inputs += [n for n in variables.inputs if n not in inputs]
        self.fmu = FmiInstance(fmu, inputs=inputs, outputs=list(variables.outputs))
        self._input_index = {name: k for k, name in enumerate(inputs)}
        for k, name in enumerate(inputs):
            self.fmu.inputs[k] = variables.start.get(name) or 0.0
        self._n_rotor_inputs = len(mapping.rotor_inputs)
        self._total = len(mapping.rotor_inputs) if mapping.total_input else None
        index = self.fmu.output_index
        defaults = [POSE_DEFAULTS[p] for p in POSE_NAMES]
        self._measured = _Picker(index, mapping.state, defaults)
        self._true = _Picker(index, mapping.true_state, defaults)
        self._record = _Picker(index, list(mapping.record_outputs), [0.0] * len(mapping.record_outputs))
        self.record_columns = list(mapping.record_columns)
        self.configure(mapping.parameters)

    def configure(self, values: Mapping[str, float | int | bool]) -> None:
        self.fmu.configure(values)

    def initialize(self) -> None:
        self.fmu.initialize()

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """Holds named non-command inputs (``ext.fx``...) at these values from the next step on."""
        unknown = sorted(set(values) - set(self._input_index))
        if unknown:
            raise KeyError(f"the FMU has no input {', '.join(unknown)}")
        for name, value in values.items():
            self.fmu.inputs[self._input_index[name]] = float(value)

    def measured(self) -> np.ndarray:
        return self._measured(self.fmu.outputs)

    def true_state(self) -> np.ndarray:
        return self._true(self.fmu.outputs)

    def record(self) -> np.ndarray:
        return self._record(self.fmu.outputs)

    def step(self, commands: np.ndarray, step_size: float) -> None:
        u = self.fmu.inputs
        n = min(len(commands), self._n_rotor_inputs)
        u[:n] = commands[:n]
        u[n : self._n_rotor_inputs] = 0.0
        if self._total is not None:
            u[self._total] = float(np.sum(commands))
        self.fmu.advance(step_size)

    def events(self) -> list[PlantEvent]:
        return self.fmu.events()

    def close(self) -> None:
        self.fmu.close()
