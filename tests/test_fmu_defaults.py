"""The FMU on its own in any FMI tool: it hovers with its own start values, describes itself, hides its
internals (only FMI functions exported)."""

from __future__ import annotations

import csv
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from cosim.config.vehicle import Vehicle

FMUSIM = Path("/work/shared/tools/fmusim/fmusim")
POSITION = ["true_px", "true_py", "true_pz"]


def _drift(p: np.ndarray) -> float:
    return float(np.max(np.linalg.norm(p - p[0], axis=1)))


def test_fmpy_hovers_with_no_start_values(fmu_path: Path) -> None:
    result = simulate_fmu(str(fmu_path), stop_time=5.0, output=POSITION)
    p = np.column_stack([result[n] for n in POSITION])
    assert result["time"][-1] == pytest.approx(5.0)
    np.testing.assert_allclose(p[0], [0.0, 0.0, 1.0], atol=1e-12)
    assert _drift(p) <= 1e-3


@pytest.mark.skipif(not FMUSIM.exists(), reason="Reference-FMUs fmusim not built")
def test_fmusim_hovers_with_no_options(fmu_path: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.csv"
        subprocess.run([str(FMUSIM), "--stop-time", "5", "--output-file", str(out), str(fmu_path)],
                       check=True, capture_output=True, timeout=60)
        with out.open() as f:
            rows = list(csv.DictReader(f))
    assert float(rows[-1]["time"]) == pytest.approx(5.0)
    p = np.array([[float(r[n]) for n in POSITION] for r in rows])
    assert _drift(p) <= 1e-3 and abs(p[0, 2] - 1.0) < 1e-12


def test_start_values_are_the_default_vehicle_at_hover(fmu_path: Path, fiberthex: Vehicle) -> None:
    md = read_model_description(str(fmu_path))
    start = {v.name: v.start for v in md.modelVariables}
    assert float(start["mass"]) == fiberthex.mass and int(start["n_rotors"]) == fiberthex.n_rotors
    hover = fiberthex.hover_forces()
    for i, f in enumerate(hover, start=1):
        assert float(start[f"f_cmd[{i}]"]) == pytest.approx(f, abs=1e-12)
        assert float(start[f"initial.gamma{i}"]) == pytest.approx(f, abs=1e-12)
    assert str(start["turbulence.enabled"]).lower() == "false" and str(start["noise.enabled"]).lower() == "false"


def test_every_real_has_a_declared_si_unit_and_a_description(fmu_path: Path) -> None:
    md = read_model_description(str(fmu_path))
    declared = {u.name: u for u in md.unitDefinitions}
    assert {"N", "m", "kg", "rad/s", "N.m"} <= declared.keys()
    assert declared["N"].baseUnit.kg == 1 and declared["N"].baseUnit.s == -2
    reals = [v for v in md.modelVariables if v.type == "Real"]
    outputs = [v for v in reals if v.causality == "output"]
    assert len(outputs) >= 90
    for v in md.modelVariables:
        assert v.description, f"{v.name} has no description"
        if v.type == "Real":
            assert v.unit in declared, f"{v.name}: unit {v.unit!r} is not declared"
    assert {v.unit for v in outputs if v.name.startswith("true_p")} == {"m"}
    assert {v.unit for v in outputs if v.name.endswith((".tx", ".ty", ".tz"))} == {"N.m"}


def _dynamic_symbols(binary: Path) -> set[str]:
    tool = shutil.which("nm")
    if tool is None:
        pytest.skip("nm not installed")
    out = subprocess.run([tool, "-D", "--defined-only", str(binary)], capture_output=True, text=True, check=True)
    return {line.split()[-1] for line in out.stdout.splitlines() if line.strip()}


def test_binary_exports_only_fmi_functions(fmu_path: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp, zipfile.ZipFile(fmu_path) as z:
        z.extract("binaries/linux64/Multirotor.so", tmp)
        symbols = _dynamic_symbols(Path(tmp) / "binaries/linux64/Multirotor.so")
    assert {"fmi2Instantiate", "fmi2DoStep", "fmi2GetReal", "fmi2SetReal"} <= symbols
    assert all(s.startswith("fmi2") for s in symbols), sorted(s for s in symbols if not s.startswith("fmi2"))


def test_physical_ranges_and_documentation(fmu_path: Path) -> None:
    md = read_model_description(str(fmu_path))
    by = {v.name: v for v in md.modelVariables}
    for name in ("true_qw", "meas_qz"):
        assert (float(by[name].min), float(by[name].max)) == (-1.0, 1.0)
    assert float(by["mass"].min) == 0.0 and by["n_rotors"].min is not None
    with zipfile.ZipFile(fmu_path) as z:
        page = z.read("documentation/index.html").decode()
    assert "How to fly it" in page
    for v in md.modelVariables:  # every variable documented, with its causality, type and unit
        row = f"<tr><td>{v.name}</td><td>{v.causality}</td><td>{v.variability}</td><td>{v.type}</td>"
        assert row + f"<td>{v.unit if v.type == 'Real' else '-'}</td>" in page, v.name
