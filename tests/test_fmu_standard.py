"""The FMU is a standard FMI 2.0 Co-Simulation FMU: it validates, other importers can run it, it is cached."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from cosim.fmu.build import ensure_fmu, inputs_hash


def test_fmpy_validate_reports_nothing(fmu_path: Path) -> None:
    assert validate_fmu(str(fmu_path)) == []


def test_fmu_contains_binary_sources_and_description(fmu_path: Path) -> None:
    names = set(zipfile.ZipFile(fmu_path).namelist())
    assert "modelDescription.xml" in names
    assert "binaries/linux64/Multirotor.so" in names
    for src in ("sources/fmi2_layer.c", "sources/model.c", "sources/mr_model.c", "sources/mr_layout.c"):
        assert src in names


def test_generic_importer_runs_it_from_start_values(fmu_path: Path) -> None:
    """FMPy's own simulate_fmu, knowing nothing of cosim: a free fall (rotors off), with start values only."""
    rotors_off = {f"f_cmd[{i}]": 0.0 for i in range(1, 9)} | {f"initial.gamma{i}": 0.0 for i in range(1, 9)}
    result = simulate_fmu(str(fmu_path), stop_time=0.5, output_interval=0.004,
                          start_values={"initial.pz": 10.0} | rotors_off, output=["true_pz", "true_vz"])
    t = result["time"]
    np.testing.assert_allclose(result["true_pz"], 10.0 - 0.5 * 9.81 * t**2, atol=1e-9)


def test_cached_build_is_reused_not_recompiled(fmu_path: Path) -> None:
    stamp = fmu_path.with_name(fmu_path.name + ".inputs-sha256")
    assert stamp.read_text().strip() == inputs_hash()
    mtime = fmu_path.stat().st_mtime_ns
    path, rebuilt = ensure_fmu(fmu_path)
    assert path == fmu_path and not rebuilt
    assert fmu_path.stat().st_mtime_ns == mtime
