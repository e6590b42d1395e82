"""The shipped reference results (fmus/reference/<vehicle>/) are what both FMUs and fmusim compute.

The files were written by ``cosim build-fmu --reference``; these tests only read them. Parameters come from
the shipped start_values.csv (not recomputed), so the files alone are enough for any importer.
"""

from __future__ import annotations

import csv
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

from cosim.config.fmu_parameters import Value
from cosim.fmu.build import fmi3_path
from cosim.fmu.reference_results import REFERENCE_DIR, STEP, read_csv, read_start_values, run, shipped_vehicles
from cosim.fmu.variables import BY_NAME
from tests.test_fmu_defaults import FMUSIM

VEHICLES = sorted(shipped_vehicles())


def _typed(values: dict[str, str]) -> dict[str, Value]:
    kinds = {"Integer": int, "Boolean": lambda s: s == "true", "Real": float}
    return {n: kinds[BY_NAME[n].type](v) for n, v in values.items()}  # type: ignore[operator]


def _reference(vehicle: str) -> tuple[dict[str, str], np.ndarray, list[str], np.ndarray]:
    d = REFERENCE_DIR / vehicle
    _, inputs = read_csv(d / "input.csv")
    names, outputs = read_csv(d / "output.csv")
    return read_start_values(d / "start_values.csv"), inputs, names, outputs


def test_every_shipped_vehicle_has_reference_results() -> None:
    assert VEHICLES and {"fiberthex", "crazyflie21"} <= set(VEHICLES)
    for vehicle in VEHICLES:
        start, inputs, names, outputs = _reference(vehicle)
        assert outputs.shape == (inputs.shape[0] + 1, len(names)) and names[0] == "time"
        assert "turbulence.enabled" in start and "wall.enabled" in start  # effects switched on
        np.testing.assert_allclose(np.diff(inputs[:, 0]), STEP, atol=1e-12)
        for effect in ("ground.fz", "wall.fx", "ceiling.fz", "turbulence.fx", "drag.fx"):
            assert np.max(np.abs(outputs[:, names.index(effect)])) > 0, f"{vehicle}: {effect} never acted"


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("vehicle", VEHICLES)
def test_both_fmus_reproduce_the_reference(fmu_path: Path, vehicle: str, version: int) -> None:
    start, inputs, names, expected = _reference(vehicle)
    path = fmu_path if version == 2 else fmi3_path(fmu_path)
    out_names, outputs = run(path, _typed(start), inputs[:, 1:])
    assert out_names == names[1:]
    np.testing.assert_allclose(outputs, expected[:, 1:], rtol=0, atol=1e-12)


def _fmi3_input(src: Path, dst: Path) -> None:
    """FMI 3 names the rotor commands as one array: fmusim reads its values space-separated in one column."""
    with src.open() as f:
        rows = list(csv.reader(f))
    with dst.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["time", "f_cmd"])
        w.writerows([[r[0], " ".join(r[1:])] for r in rows[1:]])


@pytest.mark.skipif(not FMUSIM.exists(), reason="Reference-FMUs fmusim not built")
@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("vehicle", VEHICLES)
def test_fmusim_reproduces_the_reference(fmu_path: Path, vehicle: str, version: int) -> None:
    start, _, names, expected = _reference(vehicle)
    d = REFERENCE_DIR / vehicle
    with tempfile.TemporaryDirectory() as tmp:
        input_file, out = d / "input.csv", Path(tmp) / "out.csv"
        if version == 3:
            input_file = Path(tmp) / "input3.csv"
            _fmi3_input(d / "input.csv", input_file)
        args = [a for n, v in start.items() for a in ("--start-value", n, v)]
        path = fmu_path if version == 2 else fmi3_path(fmu_path)
        subprocess.run([str(FMUSIM), *args, "--input-file", str(input_file), "--stop-time",
                        repr(float(expected[-1, 0])), "--output-file", str(out), str(path)],
                       check=True, capture_output=True, timeout=60)
        got_names, got = read_csv(out)
    assert got_names == names and got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
