"""A long PX4 ULog of an independent-simulator flight with a known effect, for identify's speed benchmark.

``python -m tests.log_writers.long_ulog OUT --minutes 10`` flies one identify test case (default
``quad_rotor_loss``: rotor 2 at 85 %) for the given time in tests/independent_sim, writes it as a ULog through
:func:`tests.log_writers.ulog.write_ulog` (PX4 quad X order, PWM µs through THR_MDL_FAC 0.4, the torque
set-points of the logged forces for the numbering check) and a vehicle file whose ``[motor]`` is PX4's curve.
It prints (and writes to ``OUT/meta.json``) where everything is. A command line, because benchmarks may not
import tests/: they run this in a subprocess and cache its output by a hash of the inputs.
"""

from __future__ import annotations

import argparse
import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd

from tests.independent_sim.cases import CASES, ENVIRONMENTS, VEHICLES
from tests.independent_sim.sim import simulate
from tests.log_writers.common import PX4_QUAD_X, Airframe, ThrustCurve
from tests.log_writers.ulog import write_ulog

#: The PX4 curve the log is written through: 0.2 N at full command, THR_MDL_FAC 0.4, PWM 1000-2000 µs.
CURVE = ThrustCurve(f_max=0.2, expo=0.4, pwm_min=1000.0, pwm_max=2000.0)
_MOTOR = "\n[motor]\n"


def torque_setpoints(df: pd.DataFrame, vehicle: Path) -> np.ndarray:
    """Body torques (FLU) the logged rotor forces make, from the vehicle file's own geometry (N m, (N, 3))."""
    d = tomllib.loads(vehicle.read_text())
    r = np.array([rot["position"] for rot in d["rotors"]], float)
    a = np.array([rot["axis"] for rot in d["rotors"]], float)
    s = np.array([rot["spin"] for rot in d["rotors"]], float)
    per_newton = np.cross(r, a) - (s * float(d["torque_coefficient"]))[:, None] * a
    f = df[[f"f{i}" for i in range(1, len(s) + 1)]].to_numpy(float)
    return np.asarray(f @ per_newton)


def px4_vehicle(source: Path, out: Path) -> Path:
    """``source`` as a PX4 quad X: spins as PX4's motor table has them (the Crazyflie's are the other way), its
    ``[motor]`` table PX4's curve (THR_MDL_FAC and PWM limits are read from the log). The flight is flown with it."""
    text = source.read_text()
    head = text[: text.index(_MOTOR)] if _MOTOR in text else text
    head = re.sub(r"^spin = (-?)1", lambda m: "spin = " + ("1" if m.group(1) else "-1"), head, flags=re.M)
    out.write_text(f"# {source.name} with PX4 quad X spins and motor model (tests/log_writers/long_ulog.py)\n"
                   + head + _MOTOR + f'kind = "px4"\nmax_thrust = {CURVE.f_max}\n')
    return out


def write_long_ulog(out: Path, case_name: str, minutes: float) -> dict[str, object]:
    """Fly ``case_name`` for ``minutes``, write OUT/flight.ulg and OUT/vehicle.toml; what was written."""
    case = CASES[case_name]
    out.mkdir(parents=True, exist_ok=True)
    vehicle = px4_vehicle(VEHICLES / case.vehicle, out / "vehicle.toml")
    df = simulate(vehicle, [(case.effects, case.flight)], 60.0 * minutes)[0]
    df[["tsx", "tsy", "tsz"]] = torque_setpoints(df, vehicle) * 20.0  # PX4's normalised set-points: any scale
    ulog = write_ulog(df, out / ".flight.tmp.ulg", Airframe(PX4_QUAD_X, CURVE), pwm=True)
    ulog = ulog.replace(out / "flight.ulg")
    meta: dict[str, object] = {
        "case": case_name, "minutes": minutes, "rows": len(df), "rate_hz": round(1.0 / float(np.median(np.diff(
            df["t"].to_numpy()))), 6), "log": str(ulog), "log_bytes": ulog.stat().st_size,
        "vehicle": str(vehicle),
        "environment": str(ENVIRONMENTS / case.environment), "expected": sorted(case.expected),
        "effects": [{"kind": e.kind, "params": e.params} for e in case.effects]}
    (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("out", type=Path, help="directory for flight.ulg, vehicle.toml and meta.json")
    parser.add_argument("--case", default="quad_rotor_loss", choices=sorted(CASES))
    parser.add_argument("--minutes", type=float, default=10.0)
    args = parser.parse_args(argv)
    print(json.dumps(write_long_ulog(args.out, args.case, args.minutes)))


if __name__ == "__main__":
    main()
