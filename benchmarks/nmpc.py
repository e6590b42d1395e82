"""NMPC benchmarks (issue #4): solve-time distribution of the nominal NMPC and the DO-NMPC (N = 20) in closed
loop on the thesis scenario, a 60 s realtime run at 250 Hz with its overrun count, and the DO-NMPC's position
error medians and ranges against the thesis's table A.4 (DESIGN.md §4).

Targets: nominal solve p50 ≤ 0.5 ms, p99 ≤ 1 ms; zero overruns in the 60 s realtime run; DO-NMPC median better
than (−1.6, 0.3, −50.1) mm on every axis with a smaller range.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.common import stats_us, write_result
from controllers.do_nmpc import DONMPCController
from controllers.nmpc.controller import NMPCController
from cosim.config.effects import Effects
from cosim.config.vehicle import Vehicle, default_vehicle_path
from cosim.master.closed_loop import fly
from cosim.master.loop import Master, RunOptions
from cosim.master.recorder import load_ticks
from cosim.master.summary import position_error_mm
from cosim.master.timing import format_causes
from cosim.scenario.loading import load_scenario, scenario_from_dict
from cosim.sdk import Controller, trace
from cosim.timing.jitter import PlatformProbes

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
THESIS_DO = {"median_mm": [-1.6, 0.3, -50.1], "range_mm": [101.8, 77.1, 786.7]}
THESIS_NOMINAL = {"median_mm": [31.8, 22.8, -88.6], "range_mm": [7.4, 8.3, 13.3]}


def step_samples(ctrl: Controller, vehicle: Vehicle, effects: Effects, ticks: int, period: float) -> np.ndarray:
    """ns per controller step in the one in-process closed loop (closed_loop.fly: plant FMU + controller, no
    bus), hover at (0, 0, 1), timed as the controller runtime times ``step()``; ``vehicle`` is the default file's."""
    sc = scenario_from_dict({
        "name": "step_samples", "duration": ticks * period, "seed": 1, "vehicle": str(default_vehicle_path()),
        "environment": "environments/big_room.toml", "effects": effects.model_dump(), "timing": {"period": period},
        "initial": {"position": [0.0, 0.0, 1.0]}, "reference": {"kind": "hover", "position": [0.0, 0.0, 1.0]},
        "controllers": [{"name": "c", "module": f"{type(ctrl).__module__}", "active": True}]}, base_dir=SCENARIOS)
    if sc.vehicle_model != vehicle:
        raise ValueError("step_samples flies the default vehicle file; the controller was built for another")
    flight = fly(sc, instances={"c": ctrl})
    return np.rint(flight.ticks["c__solve_ms"].to_numpy(dtype=float) * 1e6).astype(np.int64)


def solve_times(cls: type[NMPCController], ticks: int = 5000, params: dict | None = None) -> dict:
    """Solve-time statistics (ms) of ``cls`` on the thesis scenario, the first 500 ticks discarded."""
    sc = load_scenario(SCENARIOS / "thesis_nmpc.toml")
    vehicle, period = sc.vehicle_model, sc.timing.period
    samples = step_samples(cls(vehicle, period, params or {}), vehicle, sc.effects, ticks, period)
    s = stats_us(samples[500:])
    return {k.replace("_us", "_ms"): v / 1000 if k != "n" else v for k, v in s.items()}


def _errors(run_dir: Path, skip: float) -> dict:
    e = position_error_mm(load_ticks(run_dir), skip)
    return {"median_mm": [float(v) for v in np.median(e, axis=0)], "range_mm": [float(v) for v in np.ptp(e, axis=0)]}


def realtime_run(name: str, duration: float, runs: Path) -> dict:
    """A realtime run with a platform probe on every CPU beside it (cosim/timing/jitter.py) and the per-tick
    trace (cosim/sdk/trace.py), so each overrun can be set against what the platform did at that moment."""
    trace_dir = runs / f"{name}-trace"
    master = Master(load_scenario(SCENARIOS / f"{name}.toml"), RunOptions(mode="realtime", duration=duration,
                                                                           runs_dir=runs))
    previous = os.environ.get(trace.ENV)
    os.environ[trace.ENV] = str(trace_dir)
    try:
        with PlatformProbes(trace_dir) as probes:
            manifest = master.run()
    finally:
        if previous is None:
            os.environ.pop(trace.ENV, None)
        else:
            os.environ[trace.ENV] = previous
    active = manifest["controllers"]["active"]
    t = manifest["timing"][active]
    scheduled = dict(np.load(trace_dir / "master.npy")[:, :2].tolist())
    window_ns = round((manifest["deadline_s"] + manifest["period_s"]) * 1e9)
    overrun_ticks = [e["tick"] for e in map(json.loads, (master.run_dir / "events.jsonl").read_text().splitlines())
                     if e["event"] == "overrun" and e["controller"] == active]
    stalls = {k: probes.stall_near(scheduled[k], scheduled[k] + window_ns) for k in overrun_ticks if k in scheduled}
    return {"scenario": name, "duration_s": duration, "overruns": t["overruns"],
            "overrun_causes": t["overrun_causes"],
            # an overrun "with a platform stall": a probe above every thread of the run woke > 1 ms late on some CPU
            # while that tick's chain (schedule .. deadline + a period) ran
            "overruns_with_platform_stall": sum(1 for v in stalls.values() if v > 0),
            "overrun_ticks": {str(k): {"platform_stall_ms": v} for k, v in stalls.items()},
            "platform_probes": probes.summary(duration), "timing": manifest["timing"],
            "errors_after_5s": _errors(master.run_dir, 5.0),
            "real_time_factor": manifest["real_time_factor"]}


def _causes(rt: dict) -> str:
    """The non-zero overrun causes of a realtime run, e.g. "(delivery 1)"."""
    parts = []
    if rt["overruns"]:
        parts += [format_causes(rt["overrun_causes"]), f"{rt['overruns_with_platform_stall']} during a platform stall"]
    probes = rt["platform_probes"]
    parts.append(f"probes: {probes['stalls_over_1ms']} platform stalls > 1 ms, max {probes['max_ms']:.1f} ms")
    return f"({'; '.join(parts)})"


GP_MODEL = Path("build/gp/thesis_minimized.safetensors")  # written by `make thesis`


def gp_figures(duration: float, runs: Path) -> dict:
    """Issue #5's timing targets for the GP-NMPC on the thesis case (solve p99 ≤ 2 ms, zero overruns in 60 s
    realtime), with the model `make thesis` trains; reported as skipped, with the reason, when it is missing or
    stale."""
    from controllers.gp_nmpc import GPNMPCController
    from cosim.config.errors import ConfigError
    from cosim.gp.model_file import load_gp

    try:
        gp = load_gp(GP_MODEL)
    except ConfigError as err:
        return {"skipped": f"{err} (run `make thesis` first)"}
    return {"model": str(GP_MODEL), "training_samples": gp.header.get("train"),
            "features": gp.feature_names, "outputs": gp.target_names,
            "solve_in_process": solve_times(GPNMPCController, params={"model": str(GP_MODEL)}),
            "realtime": realtime_run("thesis_gp_minimized", duration, runs)}


def main(duration: float = 60.0) -> dict:
    from cosim.timing.jitter import wake_jitter

    nominal, do = solve_times(NMPCController), solve_times(DONMPCController)
    jitter = wake_jitter(10.0)  # the platform's own floor under the overrun counts below
    with tempfile.TemporaryDirectory(prefix="cosim-bench-") as tmp:
        rt_nominal = realtime_run("thesis_nmpc", duration, Path(tmp))
        rt_do = realtime_run("thesis_do_nmpc", duration, Path(tmp))
        gp = gp_figures(duration, Path(tmp))
    do_err = rt_do["errors_after_5s"]
    beats = all(abs(m) < abs(t) for m, t in zip(do_err["median_mm"], THESIS_DO["median_mm"])) and all(
        r < t for r, t in zip(do_err["range_mm"], THESIS_DO["range_mm"]))
    result = {
        "description": __doc__.strip().splitlines()[0],
        "solve_in_process": {"nmpc": nominal, "do_nmpc": do},
        "realtime": {"nmpc": rt_nominal, "do_nmpc": rt_do},
        "gp_nmpc": gp,
        "platform_wake_jitter": jitter,
        "thesis": {"nmpc": THESIS_NOMINAL, "do_nmpc": THESIS_DO},
        "targets": {"nmpc_p50_ms": 0.5, "nmpc_p99_ms": 1.0, "overruns": 0},
        "meets": {"nmpc_p50": nominal["p50_ms"] <= 0.5, "nmpc_p99": nominal["p99_ms"] <= 1.0,
                  "zero_overruns": rt_nominal["overruns"] == 0,
                  "zero_controller_overruns": rt_nominal["overrun_causes"]["controller"] == 0,
                  "do_beats_thesis": beats},
    }
    path = write_result("nmpc", result)
    print(f"platform: a sleeping {jitter['policy']} thread woke p99 {jitter['p99_ms']:.2f} ms, p99.9 "
          f"{jitter['p999_ms']:.2f} ms late, {jitter['stalls_over_2ms']} stalls > 2 ms in 10 s")
    print(f"nmpc: solve p50 {nominal['p50_ms']:.3f} ms p99 {nominal['p99_ms']:.3f} ms; do_nmpc p50 "
          f"{do['p50_ms']:.3f} p99 {do['p99_ms']:.3f}; {duration:.0f} s realtime overruns: nmpc "
          f"{rt_nominal['overruns']} {_causes(rt_nominal)}, do_nmpc {rt_do['overruns']} {_causes(rt_do)}; "
          f"DO medians {np.round(do_err['median_mm'], 2)} mm "
          f"ranges {np.round(do_err['range_mm'], 1)} mm (beats thesis: {beats}) -> {path}")
    if "skipped" in gp:
        print(f"gp_nmpc: skipped: {gp['skipped']}")
    else:
        g, rt = gp["solve_in_process"], gp["realtime"]
        print(f"gp_nmpc: solve p50 {g['p50_ms']:.3f} ms p99 {g['p99_ms']:.3f} ms; {duration:.0f} s realtime "
              f"overruns {rt['overruns']} {_causes(rt)}")
    return result


if __name__ == "__main__":
    main()
