"""The NMPC family on the two HPIPM + BLASFEO builds side by side (cosim/blasfeo.py): generic (casadi wheel) and
AVX2/FMA (comma-deps-acados), on the same recorded states.

The thesis pair (scenarios/thesis_nmpc.toml) is flown in lockstep once and the shadow DO-NMPC's measurements are
recorded (benchmarks/nmpc_shadow.py); they are replayed through a nominal NMPC and a DO-NMPC on each build, all
four in one process, taking turns tick by tick (the order flips every ``BLOCK`` ticks) so that machine load hits
both builds alike. Per controller and build: the RTI call (linearisation + QP + HPIPM), the whole step, QP
iterations, and how far the first planned input and the command move from the generic build's (relative to
their largest magnitude over the replay). ``python -m benchmarks.nmpc_blasfeo [DURATION]``.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from benchmarks.common import stats_us, write_result
from benchmarks.nmpc_shadow import SETTLE, record
from controllers.do_nmpc import DONMPCController
from controllers.nmpc.controller import NMPCController
from controllers.nmpc.hpipm_direct import DirectRti
from cosim import blasfeo
from cosim.sdk import Measurement

BUILDS = ("generic", "avx2")
KINDS: dict[str, type[NMPCController]] = {"nmpc": NMPCController, "do_nmpc": DONMPCController}
BLOCK = 25  # ticks before the order of the builds flips


class TimedRti(DirectRti):
    """DirectRti that keeps the wall time of every call (ns) in ``samples``."""

    samples: list[int]

    def __call__(self, z: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter_ns()
        out = super().__call__(z)
        self.samples.append(time.perf_counter_ns() - t0)
        return out


@contextmanager
def build_env(build: str) -> Iterator[None]:
    """$COSIM_BLASFEO set to ``build`` while controllers are constructed."""
    previous = os.environ.get(blasfeo.ENV)
    os.environ[blasfeo.ENV] = build
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop(blasfeo.ENV, None)
        else:
            os.environ[blasfeo.ENV] = previous


def make(cls: type[NMPCController], build: str, vehicle: Any, period: float,
         params: dict[str, Any] | None = None) -> NMPCController:
    """A controller on ``build``, its RTI call timed; ValueError if it did not get that build."""
    with build_env(build):
        c = cls(vehicle, period, params or {})
    if not isinstance(c.rti, DirectRti) or c.rti.blasfeo != build:
        raise ValueError(f"{cls.__name__}: asked for the {build} build, got {getattr(c.rti, 'blasfeo', None)}")
    c.rti.__class__ = TimedRti
    assert isinstance(c.rti, TimedRti)
    c.rti.samples = []
    return c


def replay(measurements: list[Measurement], controllers: dict[str, NMPCController]) -> dict[str, dict[str, Any]]:
    """Every measurement through every controller, alternating their order; per controller its arrays:
    step_ns, rti_ns, iterations, u0 (first planned input), command."""
    rows: dict[str, list[tuple[float, ...]]] = {name: [] for name in controllers}
    names = list(controllers)
    for k, m in enumerate(measurements):
        for name in names if (k // BLOCK) % 2 == 0 else names[::-1]:
            c = controllers[name]
            t0 = time.perf_counter_ns()
            command = c.step(m)
            step_ns = time.perf_counter_ns() - t0
            rows[name].append((step_ns, c.qp_iterations, *c.z[c.s_in["U"]][: c.dims.nu], *command))
    out = {}
    for name, c in controllers.items():
        a = np.array(rows[name], dtype=float)
        nu = c.dims.nu
        assert isinstance(c.rti, TimedRti)
        out[name] = {"step_ns": a[:, 0], "rti_ns": np.array(c.rti.samples, dtype=float), "iterations": a[:, 1],
                     "u0": a[:, 2 : 2 + nu], "command": a[:, 2 + nu :]}
    return out


def relative_change(a: np.ndarray, ref: np.ndarray) -> float:
    """max |a − ref| over the replay relative to max |ref|."""
    return float(np.abs(a - ref).max() / max(float(np.abs(ref).max()), 1e-300))


def _summary(r: dict[str, Any], ref: dict[str, Any]) -> dict[str, Any]:
    s = slice(SETTLE, None)
    return {"rti": stats_us(r["rti_ns"][s]), "step": stats_us(r["step_ns"][s]),
            "iterations_mean": float(r["iterations"][s].mean()),
            "u0_relative_change": relative_change(r["u0"], ref["u0"]),
            "command_relative_change": relative_change(r["command"], ref["command"])}


def main(duration: float = 8.0) -> dict[str, Any]:
    if blasfeo.choice(env="avx2")[0] != "avx2":
        print(f"nmpc_blasfeo: skipped ({blasfeo.choice(env='avx2')[1]})")
        return {"skipped": blasfeo.choice(env="avx2")[1]}
    measurements, vehicle, period, _ = record(duration)
    controllers = {f"{kind}/{b}": make(cls, b, vehicle, period) for kind, cls in KINDS.items() for b in BUILDS}
    raw = replay(measurements, controllers)
    results: dict[str, Any] = {}
    for kind in KINDS:
        per = {b: _summary(raw[f"{kind}/{b}"], raw[f"{kind}/generic"]) for b in BUILDS}
        g, a = per["generic"], per["avx2"]
        per["rti_p50_ratio"] = g["rti"]["p50_us"] / a["rti"]["p50_us"]
        per["step_p50_ratio"] = g["step"]["p50_us"] / a["step"]["p50_us"]
        results[kind] = per
    out = write_result("nmpc_blasfeo", {"description": __doc__.strip().splitlines()[0], "duration_s": duration,
                                        "ticks": len(measurements), "ticks_timed": len(measurements) - SETTLE,
                                        "cpu_avx2_fma": blasfeo.cpu_supports(), "builds": {
                                            "generic": "casadi wheel (GENERIC BLASFEO)",
                                            "avx2": f"{blasfeo.PACKAGE}=={blasfeo.VERSION} sha256 {blasfeo.SHA256}"},
                                        "results": results})
    for kind, per in results.items():
        g, a = per["generic"], per["avx2"]
        print(f"{kind}: RTI call p50 {g['rti']['p50_us']:.0f} -> {a['rti']['p50_us']:.0f} us "
              f"(x{per['rti_p50_ratio']:.2f}), p99 {g['rti']['p99_us']:.0f} -> {a['rti']['p99_us']:.0f} us; step p50 "
              f"{g['step']['p50_us']:.0f} -> {a['step']['p50_us']:.0f} us (x{per['step_p50_ratio']:.2f}); "
              f"QP iterations {g['iterations_mean']:.2f} / {a['iterations_mean']:.2f}; first input moved "
              f"{a['u0_relative_change']:.1e}, command {a['command_relative_change']:.1e} (relative)")
    print(f"-> {out}")
    return results


if __name__ == "__main__":
    main(*(float(a) for a in sys.argv[1:2]))
