"""The kernel steps any co-simulation FMU from its model description and a mapping file: here a one-mass FMU
(tests/fmus/onemass.c, compiled once and cached by the hash of its sources), not the multirotor."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest

from cosim.config.errors import ConfigError
from cosim.plant.mapping import ModelVariables, load_mapping
from tests.master_helpers import REPO, events, run, scenario, ticks

SRC = Path(__file__).resolve().parent / "fmus"
MAPPING = """kind = "generic"
[state]
pz = "x"
vz = "v"
[commands]
total = "F"
[record]
outputs = ["x", "v"]
[parameters]
m = {mass!r}
"""


@pytest.fixture(scope="session")
def one_mass_fmu() -> Path:
    """OneMass.fmu under build/test-fmus/<hash of its sources>/, built only when that hash is new."""
    sources = [SRC / "onemass.c", SRC / "OneMass.xml"]
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sources)).hexdigest()[:16]
    out = REPO / "build" / "test-fmus" / digest
    fmu = out / "OneMass.fmu"
    if not fmu.exists():
        tmp = out.with_name(digest + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        (tmp / "binaries" / "linux64").mkdir(parents=True)
        include = Path(fmpy.__file__).parent / "c-code"
        subprocess.run(["gcc", "-shared", "-fPIC", "-O2", f"-I{include}", "-o",
                        str(tmp / "binaries" / "linux64" / "OneMass.so"), str(SRC / "onemass.c"), "-lm"], check=True)
        with zipfile.ZipFile(tmp / "OneMass.fmu", "w") as z:
            z.write(SRC / "OneMass.xml", "modelDescription.xml")
            z.write(tmp / "binaries" / "linux64" / "OneMass.so", "binaries/linux64/OneMass.so")
        out.mkdir(parents=True, exist_ok=True)
        shutil.move(tmp / "OneMass.fmu", fmu)
        shutil.rmtree(tmp, ignore_errors=True)
    return fmu


def _with_mapping(fmu: Path, tmp: Path, mass: float) -> Path:
    here = tmp / "OneMass.fmu"
    shutil.copy(fmu, here)
    (tmp / "OneMass.mapping.toml").write_text(MAPPING.format(mass=mass))
    return here


def test_the_master_flies_a_one_mass_fmu_read_from_its_model_description(one_mass_fmu: Path, tmp_path: Path) -> None:
    sc = scenario(duration=5.0, reference={"kind": "hover", "position": [0.0, 0.0, 1.2]}, effects={})
    fmu = _with_mapping(one_mass_fmu, tmp_path, sc.vehicle_model.mass)
    manifest, run_dir = run(sc, tmp_path / "runs", fmu=fmu, fleet="inprocess")
    assert manifest["status"] == "completed" and manifest["fmu"]["path"] == str(fmu)
    df = ticks(run_dir)
    assert len(df) == 1250 and {"x", "v"} <= set(df.columns) and "gamma1" not in df.columns
    # The state message is the FMU's: z and vz mapped, the rest the identity pose.
    np.testing.assert_array_equal(df["pz"], df["x"])
    assert (df["px"] == 0).all() and (df["qw"] == 1).all()
    # Independent check of what the FMU did with the commands: x'' = sum(f) / m - g over each 4 ms tick.
    h, m, g = 0.004, sc.vehicle_model.mass, 9.81
    thrust = df[[f"f{i}" for i in range(1, sc.vehicle_model.n_rotors + 1)]].sum(axis=1).to_numpy()
    v = df["v"].to_numpy()
    np.testing.assert_allclose(np.diff(v), h * (thrust[:-1] / m - g), rtol=0, atol=1e-12)
    # The controller's loop closes through it: from 1.0 m (the FMU's start value) onto the 1.2 m reference
    # (overshoot to ~1.36 m: the geometric controller's gains are the hexacopter's, not this mass's).
    assert df["x"].iloc[0] == 1.0 and df["x"].max() > 1.2 and abs(df["x"].iloc[-1] - 1.2) < 0.02
    assert not [e for e in events(run_dir, "overrun") if e["missing"] or e["invalid"]]  # every command applied


def test_a_mapping_naming_a_variable_the_fmu_lacks_is_one_error_naming_the_field(one_mass_fmu: Path,
                                                                                  tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[state]\npz = "height"\n[commands]\ntotal = "F"\n')
    with pytest.raises(ConfigError, match=r"bad.toml: state.pz: 'height' is not an output"):
        load_mapping(bad, ModelVariables.read(one_mass_fmu), 6)
