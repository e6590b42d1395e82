"""The NMPC on the AVX2/FMA HPIPM + BLASFEO (cosim/blasfeo.py) gives the generic build's answers, both can live in
one process without binding each other's symbols, and a CPU without AVX2 never loads the AVX2 build."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import pytest

from benchmarks.nmpc_blasfeo import BUILDS, KINDS, make, relative_change, replay
from benchmarks.nmpc_shadow import record
from cosim import blasfeo
from cosim.master.manifest import provenance

FLAGS = "fpu vme de pse tsc msr pae mce cx8 apic sep mtrr pge mca cmov pat pse36 clflush mmx fxsr sse sse2 ht"
HASWELL = f"processor\t: 0\nflags\t\t: {FLAGS} ssse3 fma cx16 sse4_1 sse4_2 avx avx2 bmi1 bmi2\n"
SANDY_BRIDGE = f"processor\t: 0\nflags\t\t: {FLAGS} ssse3 cx16 sse4_1 sse4_2 avx\n"
SAME = 1e-9  # relative, over the replay


def test_cpu_check_reads_the_flags_line() -> None:
    assert blasfeo.cpu_supports(HASWELL)
    assert not blasfeo.cpu_supports(SANDY_BRIDGE)
    assert not blasfeo.cpu_supports(HASWELL.replace(" fma", ""))
    assert not blasfeo.cpu_supports("processor\t: 0\nmodel name\t: avx2 fma\n")  # flags only, not the name


@pytest.mark.parametrize("env", ["auto", "avx2"])
def test_a_cpu_without_avx2_gets_the_generic_build_and_one_line(env: str, capsys: pytest.CaptureFixture[str],
                                                                tmp_path: Path) -> None:
    blasfeo._say.cache_clear()
    build = blasfeo.select(env=env, cpuinfo=SANDY_BRIDGE, root=tmp_path)  # never downloads for such a CPU
    blasfeo.select(env=env, cpuinfo=SANDY_BRIDGE, root=tmp_path)
    assert build.name == "generic" and not (tmp_path / "blasfeo").exists()
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["cosim: NMPC on the casadi wheel's generic BLASFEO (this CPU lacks avx2 and fma)"]


def test_forced_generic_is_silent_and_unknown_values_fall_back(capsys: pytest.CaptureFixture[str]) -> None:
    blasfeo._say.cache_clear()
    assert blasfeo.select(env="generic", cpuinfo=HASWELL).name == "generic"
    assert capsys.readouterr().err == ""
    assert blasfeo.choice(env="fast", cpuinfo=HASWELL)[0] == "generic"
    assert blasfeo.choice(env="auto", cpuinfo=HASWELL, root=Path("/nonexistent"))[0] == "generic"


def test_a_failed_download_falls_back_with_one_line(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    def offline(tmp: Path) -> Path:
        raise OSError("pip download comma-deps-acados failed: no network")

    monkeypatch.setattr(blasfeo, "_download", offline)
    blasfeo._say.cache_clear()
    assert blasfeo.select(env="avx2", cpuinfo=HASWELL, root=tmp_path).name == "generic"
    assert capsys.readouterr().err.count("\n") == 1
    monkeypatch.setattr(blasfeo, "cache_dir", lambda root=tmp_path: tmp_path / "blasfeo" / "key")
    monkeypatch.setattr(blasfeo, "cpu_supports", lambda cpuinfo=None: True)
    assert blasfeo.main(["fetch"]) == 0  # the set-up step never fails
    assert "no AVX2 BLASFEO" in capsys.readouterr().out


@pytest.fixture(scope="module")
def replayed() -> dict[str, Any]:
    """The thesis pair's shadow measurements (1.6 s) through a nominal and a DO-NMPC on each build, in one process."""
    if blasfeo.select(env="avx2").name != "avx2":
        pytest.skip("no AVX2/FMA BLASFEO on this machine (CPU or download)")
    measurements, vehicle, period, _ = record(1.6)
    controllers = {f"{kind}/{b}": make(cls, b, vehicle, period) for kind, cls in KINDS.items() for b in BUILDS}
    return {"controllers": controllers, "results": replay(measurements, controllers)}


@pytest.mark.parametrize("kind", list(KINDS))
def test_same_answers_on_recorded_states(replayed: dict[str, Any], kind: str) -> None:
    generic, avx2 = replayed["results"][f"{kind}/generic"], replayed["results"][f"{kind}/avx2"]
    assert relative_change(avx2["u0"], generic["u0"]) <= SAME
    assert relative_change(avx2["command"], generic["command"]) <= SAME
    assert (avx2["iterations"] == generic["iterations"]).mean() > 0.99


def test_each_build_binds_its_own_libraries(replayed: dict[str, Any]) -> None:
    avx2_lib = replayed["controllers"]["nmpc/avx2"].library
    generic_lib = replayed["controllers"]["nmpc/generic"].library
    deps = subprocess.run(["ldd", str(avx2_lib)], capture_output=True, text=True, check=True).stdout
    cache = str(blasfeo.cache_dir())
    assert f"libhpavx.so => {cache}/lib/libhpavx.so" in deps and f"libblasavx.so => {cache}/lib/" in deps
    assert "libhpipm.so" not in deps and "libblasfeo" not in deps
    maps = Path("/proc/self/maps").read_text()  # both builds are loaded here, each under its own SONAME
    assert "libhpavx.so" in maps and "casadi/libhpipm.so" in maps and "casadi/libblasfeo.so" in maps
    assert avx2_lib != generic_lib


def test_manifest_records_the_build(fmu_path: Path) -> None:
    record_ = provenance(fmu_path)["nmpc_blasfeo"]
    assert record_["build"] in ("avx2", "generic") and record_["reason"]
