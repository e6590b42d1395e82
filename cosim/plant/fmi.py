"""One FMI 2.0 or FMI 3.0 co-simulation FMU instance, stepped in our own loop: the importer's FMI binding.

The version is read from the model description; only the bound functions differ. FMPy loads the binary and
binds the FMI functions; the per-tick path (set inputs, doStep, get outputs) calls the raw C functions with
preallocated ctypes arrays that share memory with numpy, so a tick costs a few microseconds instead of the
tens that building arrays per call would. Every non-OK status raises :class:`FmuError` carrying the FMU's own
log messages.
"""

from __future__ import annotations

import ctypes
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import FMU3Slave

from cosim.physics.params import MAX_ROTORS
from cosim.physics.plant import EXTERNAL_NAMES, MEASURED_NAMES, NU, OUTPUT_NAMES
from cosim.plant.protocol import FmuError, PlantEvent, PlantEventKind


def _address(fn: Any) -> int:
    address = ctypes.cast(fn, ctypes.c_void_p).value
    if address is None:
        raise RuntimeError("FMU function not found in its binary")
    return address


class FmiInstance:
    """One instance of an FMI 2.0 or 3.0 co-simulation FMU (by default the multirotor's inputs and outputs).

    Usage: ``FmiInstance(path)`` → :meth:`configure` parameters by FMI name → :meth:`initialize` → repeated
    :meth:`step` (read :attr:`outputs` / :attr:`measured` after each) → :meth:`close`.
    """

    def __init__(self, fmu_path: str | Path, instance_name: str = "plant", inputs: list[str] | None = None,
                 outputs: list[str] | None = None) -> None:
        self.path = Path(fmu_path)
        md = read_model_description(str(self.path))
        self.model_description = md
        self.variables = {v.name: v for v in md.modelVariables}
        self._unzip_dir = extract(str(self.path))
        self.messages: list[str] = []
        self.fmi_version = 3 if md.fmiVersion.startswith("3") else 2
        self._bind(md, instance_name)
        self._component = self._fmu.component

        commands = [f"f_cmd[{i}]" for i in range(1, MAX_ROTORS + 1)]
        # inputs / outputs: another FMU's scalar variables by name (fmi_plant.py); default the multirotor's.
        # Elements of an FMI 3 array are named name[k] as in FMI 2 (and must come whole and in order).
        self.n_inputs = NU if inputs is None else len(inputs)
        self._in_vr = self._vrs(commands + EXTERNAL_NAMES if inputs is None else inputs)
        self._out_names = outputs if outputs is not None else OUTPUT_NAMES + [f"meas_{n}" for n in MEASURED_NAMES]
        self._out_vr = self._vrs(self._out_names)
        self.inputs = np.zeros(self.n_inputs)
        """Inputs applied by the next :meth:`advance`: 8 rotor force commands then the external wrench
        [F; τ] (body frame, about the declared origin). Write in place for the fastest path."""
        self._out_values = np.zeros(len(self._out_names))
        self.output_index = {n: k for k, n in enumerate(self._out_names)}
        self._c_component = ctypes.c_void_p(self._component)
        in_args = [ctypes.c_void_p(self._in_vr.ctypes.data), ctypes.c_size_t(len(self._in_vr)),
                   ctypes.c_void_p(self.inputs.ctypes.data)]
        out_args = [ctypes.c_void_p(self._out_vr.ctypes.data), ctypes.c_size_t(len(self._out_vr)),
                    ctypes.c_void_p(self._out_values.ctypes.data)]
        if self.fmi_version == 3:  # FMI 3 get/set also take the number of values (arrays)
            in_args.append(ctypes.c_size_t(self.n_inputs))
            out_args.append(ctypes.c_size_t(len(self._out_vr)))
        self._c_in, self._c_out = tuple(in_args), tuple(out_args)
        self.time = 0.0
        self._initialized = False

    # --- set-up ---------------------------------------------------------------------------------------------
    def _bind(self, md: Any, instance_name: str) -> None:
        """Instantiate through FMPy; bind raw setReal/doStep/getReal (FMI 2) or their FMI 3 counterparts.

        Own prototypes without argtypes conversion: every argument is already a ctypes object pointing at
        preallocated memory, which is what keeps a tick at a few microseconds."""
        common = {"guid": md.guid, "unzipDirectory": self._unzip_dir,
                  "modelIdentifier": md.coSimulation.modelIdentifier, "instanceName": instance_name}
        p = ctypes.c_void_p
        if self.fmi_version == 3:
            self._fmu: Any = FMU3Slave(**common)
            self._fmu.instantiate(logMessage=self._log3)
            io = ctypes.CFUNCTYPE(ctypes.c_int, p, p, ctypes.c_size_t, p, ctypes.c_size_t)
            step = ctypes.CFUNCTYPE(ctypes.c_int, p, ctypes.c_double, ctypes.c_double, ctypes.c_bool, p, p, p, p)
            self._flags = (ctypes.c_bool * 3)()
            self._last_time = ctypes.c_double()
            base = ctypes.addressof(self._flags)
            self._step_tail: tuple[Any, ...] = (ctypes.c_bool(True), p(base), p(base + 1), p(base + 2),
                                                p(ctypes.addressof(self._last_time)))
            names = ("fmi3SetFloat64", "fmi3DoStep", "fmi3GetFloat64")
        else:
            self._fmu = FMU2Slave(**common)
            self._callbacks = self._make_callbacks()
            self._fmu.instantiate(callbacks=self._callbacks)
            io = ctypes.CFUNCTYPE(ctypes.c_int, p, p, ctypes.c_size_t, p)
            step = ctypes.CFUNCTYPE(ctypes.c_int, p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
            self._step_tail = (ctypes.c_int(1),)
            names = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
        dll = self._fmu.dll
        self._set_real = io(_address(getattr(dll, names[0])))
        self._do_step = step(_address(getattr(dll, names[1])))
        self._get_real = io(_address(getattr(dll, names[2])))

    def _log3(self, _env: Any, status: int, category: Any, message: bytes) -> None:
        self.messages.append(message.decode("utf-8", "replace") if message else "")

    def _make_callbacks(self) -> fmi2CallbackFunctions:
        from fmpy import calloc, free
        from fmpy.logging import addLoggerProxy

        def logger(_env: Any, _name: Any, status: int, category: Any, message: bytes) -> None:
            text = message.decode("utf-8", "replace") if message else ""
            self.messages.append(text)

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(cb))
        return cb

    def _vrs(self, names: list[str]) -> np.ndarray:
        """Value references of scalar names; an FMI 3 array's elements ``a[1]..a[n]`` give ``a``'s one vr."""
        vrs: list[int] = []
        k = 0
        while k < len(names):
            name = names[k]
            var = self.variables.get(name)
            if var is not None:
                vrs.append(var.valueReference)
                k += 1
                continue
            base = name.rsplit("[", 1)[0]
            array = self.variables.get(base)
            size = int(array.dimensions[0].start) if array is not None and array.dimensions else 0
            if size == 0 or names[k : k + size] != [f"{base}[{i}]" for i in range(1, size + 1)]:
                raise KeyError(f"{self.path}: FMU has no variable {name!r} (array elements must come whole, in order)")
            vrs.append(array.valueReference)  # type: ignore[union-attr]
            k += size
        return np.array(vrs, dtype=np.uint32)

    def _check(self, call: str, status: int) -> None:
        if status != 0:
            raise FmuError(call, status, list(self.messages))

    def configure(self, values: Mapping[str, float | int | bool]) -> None:
        """Set parameters (before :meth:`initialize`, or tunable ones between steps) by FMI name."""
        for name, value in values.items():
            var = self.variables.get(name)
            if var is None:
                raise KeyError(f"{self.path}: FMU has no variable {name!r}")
            vr = [var.valueReference]
            try:
                if var.type == "Real":
                    self._fmu.setReal(vr, [float(value)])
                elif var.type == "Float64":
                    self._fmu.setFloat64(vr, [float(value)])
                elif var.type == "Integer":
                    self._fmu.setInteger(vr, [int(value)])
                elif var.type == "Int32":
                    self._fmu.setInt32(vr, [int(value)])
                elif var.type == "Boolean":
                    self._fmu.setBoolean(vr, [bool(value)])
                else:
                    raise KeyError(f"{name}: unsupported type {var.type}")
            except Exception as exc:
                if isinstance(exc, KeyError):
                    raise
                raise FmuError(f"set {name}", 3, list(self.messages)) from None

    def initialize(self, start_time: float = 0.0) -> None:
        try:
            if self.fmi_version == 3:
                self._fmu.enterInitializationMode(startTime=start_time)
            else:
                self._fmu.setupExperiment(startTime=start_time)
                self._fmu.enterInitializationMode()
            self._fmu.exitInitializationMode()
        except Exception:
            raise FmuError("initialize", 3, list(self.messages)) from None
        self.time = start_time
        self._initialized = True
        self._read_outputs()

    # --- per tick -------------------------------------------------------------------------------------------
    def _read_outputs(self) -> None:
        status = self._get_real(self._c_component, *self._c_out)
        if status != 0:
            raise FmuError("fmi2GetReal", status, list(self.messages))

    def advance(self, step_size: float) -> np.ndarray:
        """Apply :attr:`inputs` for one communication step of ``step_size`` s; return the outputs array."""
        status = self._set_real(self._c_component, *self._c_in)
        if status != 0:
            raise FmuError("fmi2SetReal", status, list(self.messages))
        status = self._do_step(self._c_component, ctypes.c_double(self.time), ctypes.c_double(step_size),
                               *self._step_tail)
        if status != 0:
            raise FmuError(f"fmi2DoStep at t = {self.time:.6f} s", status, list(self.messages))
        self.time += step_size
        status = self._get_real(self._c_component, *self._c_out)
        if status != 0:
            raise FmuError("fmi2GetReal", status, list(self.messages))
        return self._out_values

    def events(self) -> list[PlantEvent]:
        """What the last :meth:`advance` reported besides its outputs: FMI 3's doStep flags (FMI 2 has none)."""
        if self.fmi_version == 2 or not any(self._flags):
            return []
        kinds = (PlantEventKind.EVENT_HANDLING_NEEDED, PlantEventKind.TERMINATE, PlantEventKind.EARLY_RETURN)
        t = self._last_time.value if self._flags[2] else self.time
        return [PlantEvent(kind, t) for kind, flag in zip(kinds, self._flags, strict=True) if flag]

    def step(self, commands: np.ndarray, step_size: float) -> np.ndarray:
        """Apply rotor force commands (N; n_rotors or 8 values) for one communication step; return outputs."""
        n = len(commands)
        self.inputs[:n] = commands
        if n < MAX_ROTORS:
            self.inputs[n:MAX_ROTORS] = 0.0
        return self.advance(step_size)

    def set_external_wrench(self, wrench: np.ndarray) -> None:
        """External [F; τ] (N, N m; body frame, about the declared origin) held from the next step on: for
        disturbances the plant's own effect library does not model (hardware-in-the-loop, test data)."""
        self.inputs[MAX_ROTORS:] = wrench

    @property
    def outputs(self) -> np.ndarray:
        """All outputs, in :attr:`output_index` order (true signals, rotor forces, effect wrenches, measured)."""
        return self._out_values

    def get(self, name: str) -> float:
        return float(self._out_values[self.output_index[name]])

    def get_real(self, names: list[str]) -> np.ndarray:
        """Any Real variables by name (slow path, for parameters and checks)."""
        vrs = [self.variables[n].valueReference for n in names]
        return np.array(self._fmu.getFloat64(vrs) if self.fmi_version == 3 else self._fmu.getReal(vrs))

    def close(self) -> None:
        if getattr(self, "_fmu", None) is None:
            return
        try:
            if self._initialized:
                self._fmu.terminate()
        except Exception:
            pass
        self._fmu.freeInstance()
        self._fmu = None
        shutil.rmtree(self._unzip_dir, ignore_errors=True)

    def __enter__(self) -> FmiInstance:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
