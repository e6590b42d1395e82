"""What the shadow DO-NMPC's QP costs in the thesis pair, and what HPIPM's settings would change.

In scenarios/thesis_nmpc.toml the DO-NMPC shadows the nominal NMPC, whose model lacks the 2.6 N offsets; it is the
in-process fleet's critical path (benchmarks/fleet.py). The measurements it got in a lockstep run are recorded,
then replayed through fresh DO-NMPCs with other HPIPM settings, side by side: QP iterations per tick, step time,
how far the first planned input moves from the default setting's, and how many of the plan's rotor-force nodes
rest on the lower force bound (the reason for the iterations). The settings include the QP's units of γ and γ̇
(``qp_force_scale``, ``qp_rate_scale``: same QP, another interior-point path). A shadow's measurements do not
depend on its own answers, so the replay is exact. The first ``SETTLE`` ticks (the observer's hold and its
convergence) are left out.
"""

from __future__ import annotations

import copy
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import write_result
from controllers.do_nmpc import DONMPCController
from controllers.nmpc.controller import NMPCController
from cosim import blasfeo
from cosim.master.closed_loop import fly
from cosim.scenario.loading import load_scenario
from cosim.sdk import Measurement

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "thesis_nmpc.toml"
SETTLE = 300  # ticks: 1 s of observer hold plus its convergence
# The same replay with every QP solved to 1e-10: each setting's distance from it. In RTI a difference carries over
# from tick to tick (the next QP is linearised at this one's plan), so even the default's is ~4e-4.
TIGHT = {"qp_tol": 1e-10, "qp_max_iter": 100}
AB = ("default", "rate_x0.01")  # timed again in turns, ROUNDS times each: step p50 differences of ~10 %
ROUNDS = 5
SETTINGS: dict[str, dict[str, Any]] = {
    "default": {}, "warm_start_primal": {"qp_warm_start": 1}, "no_warm_start": {"qp_warm_start": 0},
    "tol_1e-5": {"qp_tol": 1e-5}, "tol_1e-4": {"qp_tol": 1e-4}, "mode_speed": {"hpipm_mode": "speed"},
    "force_x10": {"qp_force_scale": 10.0}, "force_x100": {"qp_force_scale": 100.0},
    "force_x0.1": {"qp_force_scale": 0.1}, "rate_x0.1": {"qp_rate_scale": 0.1}, "rate_x0.01": {"qp_rate_scale": 0.01},
    "rate_x0.001": {"qp_rate_scale": 0.001}, "force_x10_rate_x0.01": {"qp_force_scale": 10.0, "qp_rate_scale": 0.01},
    "rate_x0.01_tol_1e-7": {"qp_rate_scale": 0.01, "qp_tol": 1e-7},
}


def _nodes_on_lower_bound(c: NMPCController) -> int:
    gamma = c.z[c.s_in["X"]].reshape(-1, c.dims.nx)[:, 12:]
    return int(np.sum(gamma < c.vehicle.force_limits[0] + 1e-3))


class _Recording(DONMPCController):
    """The scenario's DO-NMPC, keeping a copy of every measurement it is given."""

    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self.seen: list[Measurement] = []

    def step(self, m: Measurement) -> np.ndarray:
        self.seen.append(copy.deepcopy(m))
        return super().step(m)


class _Counting(NMPCController):
    """The active nominal NMPC, counting its QP iterations and plan nodes on the bound, for comparison."""

    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self.counts: list[tuple[int, int]] = []

    def step(self, m: Measurement) -> np.ndarray:
        forces = super().step(m)
        self.counts.append((self.qp_iterations, _nodes_on_lower_bound(self)))
        return forces


def record(duration: float) -> tuple[list[Measurement], Any, float, dict[str, float]]:
    sc = load_scenario(SCENARIO).with_overrides(duration=duration, mode="lockstep")
    (active, params_a), (standby, params_s) = ((c.name, dict(c.params)) for c in sc.controllers)
    nominal = _Counting(sc.vehicle_model, sc.timing.period, params_a)
    shadow = _Recording(sc.vehicle_model, sc.timing.period, params_s)
    fly(sc, instances={active: nominal, standby: shadow})
    counts = np.array(nominal.counts[SETTLE:], dtype=float)
    return shadow.seen, sc.vehicle_model, sc.timing.period, {
        "iterations_mean": float(counts[:, 0].mean()), "nodes_on_lower_bound_mean": float(counts[:, 1].mean())}


def replay(measurements: list[Measurement], vehicle: Any, period: float, params: dict[str, Any]) -> dict[str, Any]:
    c = DONMPCController(vehicle, period, params)
    rows = []
    for m in measurements:
        t0 = time.perf_counter_ns()
        c.step(m)
        step_ns = time.perf_counter_ns() - t0
        rows.append((c.qp_iterations, step_ns, _nodes_on_lower_bound(c), *c.z[c.s_in["U"]][: c.dims.nu]))
    a = np.array(rows, dtype=float)[SETTLE:]
    return {"iterations_mean": float(a[:, 0].mean()), "step_us_p50": float(np.median(a[:, 1]) / 1e3),
            "nodes_on_lower_bound_mean": float(a[:, 2].mean()), "u0": a[:, 3:]}


def interleaved(measurements: list[Measurement], vehicle: Any, period: float) -> dict[str, float]:
    """Median over ROUNDS of the step p50 of each AB setting, the settings taking turns (same machine state)."""
    p50: dict[str, list[float]] = {name: [] for name in AB}
    for _ in range(ROUNDS):
        for name in AB:
            p50[name].append(replay(measurements, vehicle, period, SETTINGS[name])["step_us_p50"])
    return {name: float(np.median(v)) for name, v in p50.items()}


def main(duration: float = 4.0) -> dict[str, Any]:
    measurements, vehicle, period, active = record(duration)
    results = {name: replay(measurements, vehicle, period, p) for name, p in SETTINGS.items()}
    ab = interleaved(measurements, vehicle, period)
    ref, tight = results["default"]["u0"], replay(measurements, vehicle, period, TIGHT)["u0"]
    scale = float(np.abs(ref).max())
    for r in results.values():
        u0 = r.pop("u0")
        r["u0_max_change_fraction"] = float(np.abs(u0 - ref).max() / scale)
        r["u0_max_error_fraction"] = float(np.abs(u0 - tight).max() / scale)
    out = write_result("nmpc_shadow", {"description": __doc__.strip().splitlines()[0], "duration_s": duration,
                                       "ticks_compared": len(measurements) - SETTLE, "settings": SETTINGS,
                                       "blasfeo": blasfeo.select().name,
                                       "active_nominal": active, "results": results,
                                       "interleaved_step_us_p50": ab, "rounds": ROUNDS})
    print(f"active nominal NMPC: {active['iterations_mean']:.2f} QP iterations/tick, "
          f"{active['nodes_on_lower_bound_mean']:.1f} plan nodes at the 0 N bound; the shadow DO-NMPC replayed:")
    for name, r in results.items():
        print(f"{name:18s} {r['iterations_mean']:5.2f} QP iterations/tick, step p50 {r['step_us_p50']:6.0f} us, "
              f"{r['nodes_on_lower_bound_mean']:4.1f} plan nodes at the 0 N bound, first input moved "
              f"{r['u0_max_change_fraction']:.2%} at most, {r['u0_max_error_fraction']:.2%} from the tight solve")
    print("in turns, median of", ROUNDS, "step p50s:", ", ".join(f"{k} {v:.0f} us" for k, v in ab.items()))
    print(f"-> {out}")
    return results


if __name__ == "__main__":
    main(*(float(a) for a in sys.argv[1:2]))
