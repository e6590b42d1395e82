"""µs per control tick of the plant FMU from Python, side by side with a trivial FMU through the same calls.

One tick is ``FmiInstance.step``: setReal (rotor commands + external wrench) + doStep (4 ms) + getReal (every
output), the master's own path. The trivial FMU (``benchmarks/trivial_fmu/trivial.c``, built here, cached by a
hash of its inputs) declares the plant's Real variables with the same value references, so ``FmiInstance`` drives
it through the same Python and ctypes calls; its doStep only advances time. Both run the same closed loop: the
baseline controller computes 6 rotor commands between ticks (outside the timed region; the trivial FMU's
controller sees a fixed hover pose), so both ticks meet the same cache state, in alternating blocks so machine
load hits them alike. The plant hovers 0.3 m from a wall, 0.5 m over the floor, under a ceiling, every effect
on. The ratio of the two medians is what the plant's physics costs over the bare calls. Target:
p50 ratio <= 2.5.
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

from benchmarks.common import stats_us, write_result
from controllers.geometric import GeometricController
from cosim.config.effects import Effects
from cosim.config.environment import load_environment
from cosim.config.fmu_parameters import plant_parameters
from cosim.config.loading import repo_root
from cosim.config.vehicle import default_vehicle_path, load_vehicle
from cosim.fmu.build import OUR_CFLAGS, _compiler, _fmi_headers, ensure_fmu
from cosim.fmu.variables import VARIABLES
from cosim.plant.fmi import FmiInstance

TARGET_RATIO = 2.5
TRIVIAL_SOURCE = Path(__file__).with_name("trivial_fmu") / "trivial.c"
PERIOD = 0.004


def _trivial_description(guid: str) -> str:
    reals = [v for v in VARIABLES if v.type == "Real" and v.causality != "parameter"]
    rows = []
    for v in reals:
        start = f' start="{v.start if v.causality == "input" else 0.0!r}"'
        initial = ' initial="exact"' if v.causality == "output" else ""
        rows.append(f'    <ScalarVariable name="{v.name}" valueReference="{v.vr}" causality="{v.causality}" '
                    f'variability="continuous"{initial}><Real{start}/></ScalarVariable>')
    outputs = [k for k, v in enumerate(reals, start=1) if v.causality == "output"]
    return "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName="Trivial" guid="{guid}">',
        '  <CoSimulation modelIdentifier="Trivial" canHandleVariableCommunicationStepSize="true"/>',
        "  <ModelVariables>", *rows, "  </ModelVariables>",
        "  <ModelStructure>", "    <Outputs>", *[f'      <Unknown index="{i}"/>' for i in outputs],
        "    </Outputs>", "  </ModelStructure>", "</fmiModelDescription>", ""])


def ensure_trivial_fmu(directory: Path) -> Path:
    """The trivial FMU, rebuilt only when its source, flags or variable table change."""
    n_real = max(v.vr for v in VARIABLES if v.type == "Real") + 1
    description = _trivial_description("{00000000-0000-0000-0000-000000000018}")
    digest = hashlib.sha256(TRIVIAL_SOURCE.read_bytes() + description.encode() + str(OUR_CFLAGS).encode())
    path = directory / f"Trivial-{digest.hexdigest()[:16]}.fmu"
    if path.exists():
        return path
    with tempfile.TemporaryDirectory() as tmp:
        binary = Path(tmp) / "Trivial.so"
        cmd = [_compiler(), *OUR_CFLAGS, f"-DTRIVIAL_NREAL={n_real}", "-I", str(_fmi_headers()), "-shared",
               str(TRIVIAL_SOURCE), "-o", str(binary)]
        subprocess.run(cmd, check=True, capture_output=True)
        partial = path.with_suffix(".partial")
        with zipfile.ZipFile(partial, "w") as z:
            z.writestr("modelDescription.xml", description)
            z.write(binary, "binaries/linux64/Trivial.so")
        partial.replace(path)
    return path


def _block(plant: FmiInstance, controller: GeometricController, ref: np.ndarray, ticks: int, out: list[int],
           pose: np.ndarray | None = None) -> None:
    """``ticks`` closed-loop ticks; the controller runs between ticks in both loops (same cache pressure).
    With ``pose`` (the trivial FMU, whose outputs are zeros) the controller sees that fixed pose."""
    i = plant.output_index["meas_px"]
    y = plant.outputs
    for _ in range(ticks):
        m = y[i : i + 13] if pose is None else pose
        cmd = controller.step(m[0:3], m[3:7], m[7:10], m[10:13], ref)
        t0 = time.perf_counter_ns()
        y = plant.step(cmd, PERIOD)
        out.append(time.perf_counter_ns() - t0)


def measure(effects: Effects, ticks: int, block: int = 500) -> tuple[np.ndarray, np.ndarray]:
    """(plant, trivial) tick samples in ns, timed in alternating blocks of ``block`` ticks."""
    path, _ = ensure_fmu()
    vehicle = load_vehicle(default_vehicle_path())
    env = load_environment(repo_root() / "scenarios" / "environments" / "small_room.toml")
    position = (0.6, 0.0, 0.5)
    controller = GeometricController(vehicle, PERIOD)
    plant_ns: list[int] = []
    trivial_ns: list[int] = []
    with FmiInstance(path) as plant, FmiInstance(ensure_trivial_fmu(path.parent), "trivial") as trivial:
        plant.configure(plant_parameters(vehicle, env, effects, initial_position=position, seed=1))
        plant.initialize()
        trivial.initialize()
        ref = np.array(position)
        hover_pose = np.array([*position, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        trivial_controller = GeometricController(vehicle, PERIOD)
        while len(plant_ns) < ticks:
            _block(plant, controller, ref, block, plant_ns)
            _block(trivial, trivial_controller, ref, block, trivial_ns, hover_pose)
    return np.array(plant_ns[:ticks]), np.array(trivial_ns[:ticks])


def main(ticks: int = 20000) -> dict:
    plant, trivial = measure(Effects.all_on(), ticks)
    plant_off, _ = measure(Effects(), ticks // 4)
    on, base, off = stats_us(plant), stats_us(trivial), stats_us(plant_off)
    ratio = on["p50_us"] / base["p50_us"]
    result = {
        "description": __doc__.strip().splitlines()[0],
        "ticks": ticks, "communication_step_s": PERIOD, "internal_step_s": 0.001,
        "all_effects": on, "trivial_fmu": base, "no_effects": off,
        "ratio_p50": ratio, "ratio_p99": on["p99_us"] / base["p99_us"],
        "target_ratio_p50": TARGET_RATIO, "meets_target": ratio <= TARGET_RATIO,
    }
    path = write_result("fmu_tick", result)
    print(f"fmu_tick: plant (all effects) p50 {on['p50_us']:.2f} µs p99 {on['p99_us']:.2f} µs; trivial FMU p50 "
          f"{base['p50_us']:.2f} µs p99 {base['p99_us']:.2f} µs; ratio p50 {ratio:.2f} (target ≤ {TARGET_RATIO}); "
          f"no effects p50 {off['p50_us']:.2f} µs -> {path}")
    return result


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20000)
