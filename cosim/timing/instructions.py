"""Deterministic instruction counts with valgrind's callgrind, for code that is deterministic.

The workload runs in a child process (``python -m cosim.timing.instructions SPEC_JSON``) under
``valgrind --tool=callgrind --instr-atstart=no``: start-up, imports and construction run uninstrumented (about
5× slower than native, not 50×); the child then switches instrumentation on through callgrind client requests (a
tiny C helper compiled once into ``build/timing/``), warms up, and counts only the measured calls, each region
dumped to its own file and read back here. Counts are guest instructions (``Ir``): independent of machine load,
a little dependent on the toolchain, which the budgets' tolerances absorb.

Regions, per call, less the cost of the calls that delimit them (measured in an empty region): controller
``step`` (one ``controller.step(m)`` in the closed loop of :mod:`cosim.timing.workload`, averaged over ``ticks``
ticks after ``warmup``); controller ``rti`` (one call of the compiled RTI on the packed input ``z`` it had after
the warm-up, repeated ``rti_calls`` times: the first settles HPIPM's warm start, then the work repeats); and
``plant_step`` (one :meth:`cosim.plant.fmi.FmiInstance.step` under the geometric controller 0.3 m from a wall
of the small room with every effect on: what ``benchmarks/fmu_tick.py`` times).
"""

from __future__ import annotations

import ctypes
import gc
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.config.loading import repo_root

HELPER_SOURCE = r"""
#include <valgrind/callgrind.h>
void cg_start(void) { CALLGRIND_START_INSTRUMENTATION; }
void cg_stop(void) { CALLGRIND_STOP_INSTRUMENTATION; }
void cg_zero(void) { CALLGRIND_ZERO_STATS; }
void cg_toggle(void) { CALLGRIND_TOGGLE_COLLECT; }
void cg_dump(const char *label) { CALLGRIND_DUMP_STATS_AT(label); }
"""
BUILD = repo_root() / "build" / "timing"


class CountingUnavailableError(RuntimeError):
    """valgrind (or its callgrind.h header, or gcc) is missing: instruction counts cannot be taken here."""


@dataclass
class Workload:
    """A controller to count: ``label`` names its regions (``<label>.step``, ``<label>.rti``)."""

    label: str
    factory: str
    params: dict[str, Any] = field(default_factory=dict)
    scenario: str = "scenarios/thesis_nmpc.toml"


@dataclass
class CountSpec:
    """One child run: ``kind`` ``"controllers"`` (each workload's ``step`` region and, if it has ``.rti``, its
    ``rti`` region, one after the other in one process) or ``"plant"`` (region ``plant_step``)."""

    kind: str
    controllers: list[Workload] = field(default_factory=list)
    warmup: int = 25
    ticks: int = 20
    rti_calls: int = 20

    def to_json(self) -> str:
        return json.dumps({**self.__dict__, "controllers": [w.__dict__ for w in self.controllers]})

    @classmethod
    def from_json(cls, text: str) -> CountSpec:
        data = json.loads(text)
        data["controllers"] = [Workload(**w) for w in data.get("controllers", [])]
        return cls(**data)

    def describe(self) -> str:
        return ", ".join(w.label for w in self.controllers) if self.controllers else self.kind


def plant_spec(warmup: int = 50, ticks: int = 250) -> CountSpec:
    return CountSpec("plant", warmup=warmup, ticks=ticks)


def unavailable_reason() -> str | None:
    """Why instruction counts cannot be taken on this machine (None if they can)."""
    if shutil.which("valgrind") is None:
        return "valgrind is not installed (apt-get install valgrind)"
    if shutil.which("gcc") is None:
        return "gcc is not installed"
    try:
        helper_library()
    except CountingUnavailableError as exc:
        return str(exc)
    return None


def helper_library() -> Path:
    """The compiled client-request helper (cached by a hash of its source)."""
    digest = hashlib.sha256(HELPER_SOURCE.encode()).hexdigest()[:12]
    lib = BUILD / f"cgmark-{digest}.so"
    if lib.exists():
        return lib
    BUILD.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=BUILD) as tmp:
        src = Path(tmp) / "cgmark.c"
        src.write_text(HELPER_SOURCE)
        out = Path(tmp) / "cgmark.so"
        result = subprocess.run(["gcc", "-O1", "-fPIC", "-shared", str(src), "-o", str(out)], capture_output=True,
                                text=True, check=False)
        if result.returncode != 0:
            raise CountingUnavailableError("cannot compile the callgrind helper (is valgrind's callgrind.h "
                                           f"installed?): {result.stderr.strip()[-300:]}")
        out.replace(lib)
    return lib


_TOTALS = re.compile(r"^(?:totals|summary):\s*(\d+)", re.MULTILINE)
_TRIGGER = re.compile(r"^desc:\s*Trigger:\s*Client Request:\s*(\S+)", re.MULTILINE)


def _read_dumps(out_dir: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    for path in sorted(out_dir.glob("cg.out*")):
        text = path.read_text(errors="replace")
        label, total = _TRIGGER.search(text), _TOTALS.search(text)
        if label and total:
            counts[label.group(1)] = int(total.group(1))
    return counts


def count(spec: CountSpec, timeout_s: float = 300.0) -> dict[str, float]:
    """Instructions per call of each region of ``spec``'s workload (see the module doc): ``{"plant_step": …}``
    or ``{"<label>.step": …, "<label>.rti": …}``."""
    reason = unavailable_reason()
    if reason:
        raise CountingUnavailableError(reason)
    with tempfile.TemporaryDirectory(prefix="cosim-callgrind-") as tmp:
        out_dir = Path(tmp)
        cmd = ["valgrind", "--tool=callgrind", "--instr-atstart=no", "--collect-atstart=no",
               f"--callgrind-out-file={out_dir / 'cg.out'}", f"--log-file={out_dir / 'valgrind.log'}",
               "--dump-line=no", "--compress-strings=no"]
        cmd += [sys.executable, "-m", "cosim.timing.instructions", spec.to_json()]
        env = {**os.environ, "PYTHONHASHSEED": "0", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
               "MKL_NUM_THREADS": "1", "COSIM_TIMING_HELPER": str(helper_library())}
        try:
            result = subprocess.run(cmd, capture_output=True, text=True, cwd=repo_root(), env=env,
                                    timeout=timeout_s, check=False)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"callgrind run of {spec.describe()} took over {timeout_s:.0f} s") from None
        if result.returncode != 0:
            log = (out_dir / "valgrind.log").read_text(errors="replace")[-2000:] if (
                out_dir / "valgrind.log").exists() else ""
            raise RuntimeError(f"callgrind run of {spec.describe()} failed (exit {result.returncode}):\n"
                               f"{result.stderr[-3000:]}\n{log}")
        calls = json.loads(result.stdout.strip().splitlines()[-1])
        dumps = _read_dumps(out_dir)
    empty_calls = calls.pop("empty_calls")
    missing = [r for r in [*calls, "empty"] if r not in dumps]
    if missing:
        raise RuntimeError(f"callgrind wrote no dump for region(s) {missing} (got {sorted(dumps)})")
    overhead = dumps["empty"] / empty_calls
    return {region: dumps[region] / n - overhead for region, n in calls.items()}


# --- the child ------------------------------------------------------------------------------------------------
class _Marks:
    def __init__(self) -> None:
        path = os.environ.get("COSIM_TIMING_HELPER") or str(helper_library())
        lib = ctypes.CDLL(path)
        self.start, self.stop, self.zero, self.toggle = lib.cg_start, lib.cg_stop, lib.cg_zero, lib.cg_toggle
        self._dump = lib.cg_dump
        self._dump.argtypes = [ctypes.c_char_p]

    def dump(self, label: str) -> None:
        self._dump(label.encode())


def _child(spec: CountSpec) -> dict[str, int]:
    marks = _Marks()
    n = spec.ticks
    if spec.kind == "plant":
        _plant_child(spec, marks)
        return {"plant_step": n, "empty_calls": n}
    from cosim.timing.workload import make_loop

    calls: dict[str, int] = {}
    toggle = marks.toggle
    marks.start()
    marks.zero()
    for _ in range(n):
        toggle()
        toggle()
    marks.dump("empty")
    calls["empty_calls"] = n
    marks.stop()
    for w in spec.controllers:
        with make_loop(w.factory, w.scenario, w.params) as loop:
            ctrl = loop.controller
            loop.run(spec.warmup)
            gc.collect()
            gc.disable()
            marks.start()
            # Two more ticks with instrumentation on, so that nothing first-time is counted.
            loop.run(2)
            z = getattr(ctrl, "z", None)
            z = z.copy() if z is not None else None
            marks.zero()
            for _ in range(n):
                m = loop.measurement()
                toggle()
                cmd = ctrl.step(m)
                toggle()
                loop.apply(cmd)
            marks.dump(f"{w.label}.step")
            calls[f"{w.label}.step"] = n
            rti = getattr(ctrl, "rti", None)
            if rti is not None and z is not None:
                rti(z)
                marks.zero()
                for _ in range(spec.rti_calls):
                    toggle()
                    rti(z)
                    toggle()
                marks.dump(f"{w.label}.rti")
                calls[f"{w.label}.rti"] = spec.rti_calls
            marks.stop()
            gc.enable()
    return calls


def _plant_child(spec: CountSpec, marks: _Marks) -> None:
    import numpy as np

    from cosim.config.effects import Effects
    from cosim.config.environment import load_environment
    from cosim.config.fmu_parameters import plant_parameters
    from cosim.config.vehicle import default_vehicle_path, load_vehicle
    from cosim.fmu.build import ensure_fmu
    from cosim.plant.fmi import FmiInstance
    from cosim.sdk import Measurement
    from cosim.sdk.loading import controller_class

    vehicle = load_vehicle(default_vehicle_path())
    env = load_environment(repo_root() / "scenarios" / "environments" / "small_room.toml")
    position = (0.6, 0.0, 0.5)
    period = 0.004
    controller = controller_class("controllers.geometric")(vehicle, period, {})  # by name (layering)
    with FmiInstance(ensure_fmu()[0]) as plant:
        plant.configure(plant_parameters(vehicle, env, Effects.all_on(), initial_position=position, seed=1))
        plant.initialize()
        i = plant.output_index["meas_px"]
        ref, zero = np.array(position), np.zeros(3)

        toggle = marks.toggle

        def command() -> np.ndarray:
            y = plant.outputs[i : i + 13]
            return controller.step(Measurement(0, 0.0, y[0:3], y[3:7], y[7:10], y[10:13], ref, zero, zero, 0.0,
                                               period, True))

        for _ in range(spec.warmup):
            plant.step(command(), period)
        gc.collect()
        gc.disable()
        marks.start()
        plant.step(command(), period)
        marks.zero()
        for _ in range(spec.ticks):
            toggle()
            toggle()
        marks.dump("empty")
        marks.zero()
        for _ in range(spec.ticks):
            cmd = command()
            toggle()
            plant.step(cmd, period)
            toggle()
        marks.dump("plant_step")
        gc.enable()


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    spec = CountSpec.from_json(args[0])
    calls = _child(spec)
    print(json.dumps(calls))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
