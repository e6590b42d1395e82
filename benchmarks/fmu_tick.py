"""µs per control tick of the plant FMU from Python: setReal (8 commands) + doStep (4 ms) + getReal (all outputs).

Measured in a realistic closed loop (the baseline controller holds a hover 0.3 m from a wall, 0.5 m over the
floor, under a ceiling, every effect on) so the numbers include every effect's real cost; the controller's own
time is outside the timed region. Target (issue #2): median ≤ 15 µs on the 2-core dev machine.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.common import stats_us, write_result
from controllers.geometric import GeometricController
from cosim.config.effects import Effects
from cosim.config.environment import load_environment
from cosim.config.loading import repo_root
from cosim.config.vehicle import default_vehicle_path, load_vehicle
from cosim.fmu.build import ensure_fmu
from cosim.fmu.parameters import plant_parameters
from cosim.fmu.plant_fmu import PlantFMU

TARGET_P50_US = 15.0


def measure(effects: Effects, ticks: int, period: float = 0.004) -> np.ndarray:
    path, _ = ensure_fmu()
    vehicle = load_vehicle(default_vehicle_path())
    env = load_environment(repo_root() / "scenarios" / "environments" / "small_room.toml")
    position = (0.6, 0.0, 0.5)
    controller = GeometricController(vehicle, period)
    samples = np.empty(ticks, dtype=np.int64)
    with PlantFMU(path) as plant:
        plant.configure(plant_parameters(vehicle, env, effects, initial_position=position, seed=1))
        plant.initialize()
        i = plant.output_index["meas_px"]
        ref = np.array(position)
        y = plant.outputs
        for k in range(ticks):
            m = y[i : i + 13]
            cmd = controller.step(m[0:3], m[3:7], m[7:10], m[10:13], ref)
            t0 = time.perf_counter_ns()
            y = plant.step(cmd, period)
            samples[k] = time.perf_counter_ns() - t0
    return samples


def main(ticks: int = 20000) -> dict:
    all_on = stats_us(measure(Effects.all_on(), ticks))
    none = stats_us(measure(Effects(), ticks))
    result = {
        "description": __doc__.strip().splitlines()[0],
        "ticks": ticks, "communication_step_s": 0.004, "internal_step_s": 0.001,
        "all_effects": all_on, "no_effects": none,
        "target_p50_us": TARGET_P50_US, "meets_target": all_on["p50_us"] <= TARGET_P50_US,
    }
    path = write_result("fmu_tick", result)
    print(f"fmu_tick: all effects p50 {all_on['p50_us']:.2f} µs p99 {all_on['p99_us']:.2f} µs; "
          f"no effects p50 {none['p50_us']:.2f} µs (target p50 ≤ {TARGET_P50_US} µs) -> {path}")
    return result


if __name__ == "__main__":
    main()
