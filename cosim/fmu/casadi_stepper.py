"""Reference stepping of the plant straight from the CasADi Functions (CasADi's VM, no generated C).

It follows the FMU's algorithm (fmus/src/model.c) step for step: the same parameter assembly, the same
sub-step count ``ceil(H / h_max)``, the same seeded noise streams. Tests compare it with the compiled FMU to
prove the FMU is the model and nothing else; it is slow (tens of µs per call) and not for closed loops.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import casadi as ca
import numpy as np

from cosim.fmu.prng import STREAM_SENSOR, STREAM_TURBULENCE, stream
from cosim.fmu.variables import BY_NAME, VARIABLES
from cosim.physics.params import MAX_ROTORS, MAX_WALLS, PARAM_INDEX, default_vector
from cosim.physics.plant import INITIAL_NAMES, N_SENSOR_NOISE, NU, NW, build_functions


class ReferencePlant:
    def __init__(self, values: Mapping[str, float | int | bool], functions: dict[str, ca.Function] | None = None):
        self.f = functions or build_functions()
        # Unset values are the FMU's own start values (the flyable default), as in the FMU.
        P = default_vector()
        for v in VARIABLES:
            if v.p_index >= 0:
                P[v.p_index] = float(v.start or 0.0)
        initial = [float(BY_NAME[n].start or 0.0) for n in INITIAL_NAMES]
        self.step_max = float(BY_NAME["solver_step_max"].start or 0.0)
        ints = {n: int(BY_NAME[n].start or 0) for n in ("n_rotors", "n_walls", "seed")}
        for name, value in values.items():
            if name in ints:
                ints[name] = int(value)
            elif name == "solver_step_max":
                self.step_max = float(value)
            elif name in INITIAL_NAMES:
                initial[INITIAL_NAMES.index(name)] = float(value)
            elif name in PARAM_INDEX:
                P[PARAM_INDEX[name]] = float(value)
            else:
                raise KeyError(f"unknown plant variable {name!r}")
        for i in range(MAX_ROTORS):
            P[PARAM_INDEX[f"rotor[{i + 1}].active"]] = 1.0 if i < ints["n_rotors"] else 0.0
        for j in range(MAX_WALLS):
            P[PARAM_INDEX[f"wall[{j + 1}].active"]] = 1.0 if j < ints["n_walls"] else 0.0
        self.P = ca.DM(P)
        self.D = self.f["mr_derive"](self.P)
        self.turbulence = stream(ints["seed"], STREAM_TURBULENCE)
        self.sensor = stream(ints["seed"], STREAM_SENSOR)
        self.x = self.f["mr_init"](self.P, ca.DM(initial))
        self.prox = self.f["mr_proximity"](self.x, self.P, self.D)
        self.time = 0.0
        self.u = np.zeros(NU)
        self._outputs()

    def _outputs(self) -> None:
        self.outputs = np.asarray(self.f["mr_outputs"](self.x, self.u, self.prox, self.P, self.D)).ravel()
        noise = ca.DM(self.sensor.normals(N_SENSOR_NOISE))
        self.measured = np.asarray(self.f["mr_measure"](self.x, noise, self.P)).ravel()

    def step(self, commands: np.ndarray, step_size: float, external: np.ndarray | None = None) -> None:
        u = np.zeros(NU)
        u[: len(commands)] = commands
        if external is not None:
            u[MAX_ROTORS:] = external
        self.u = u
        n = max(1, math.ceil(step_size / self.step_max - 1e-9))
        h = step_size / n
        for _ in range(n):
            white = ca.DM(self.turbulence.normals(NW))
            self.x, self.prox = self.f["mr_step"](self.x, u, white, self.prox, self.P, self.D, h)
        self.time += step_size
        self._outputs()
