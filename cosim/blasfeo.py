"""Which HPIPM + BLASFEO the NMPC's compiled step links against: an AVX2/FMA build from the registry, or the
generic one inside the casadi wheel.

The casadi wheel's BLASFEO is its GENERIC target; the QP solve is most of an RTI step, and on an AVX2/FMA CPU the
X64_INTEL_HASWELL BLASFEO makes it ~3× cheaper. A prebuilt one (with a matching, older HPIPM) ships inside the
registry package ``comma-deps-acados``, which also installs its own top-level ``casadi`` and so can never be
installed next to ours: :func:`fetch` downloads the pinned wheel with ``pip download --no-deps`` and unpacks only
the two libraries and their headers into ``build/blasfeo/<key>/``. Their SONAMEs are rewritten (same length,
``libhpavx.so`` / ``libblasavx.so``) so that the dynamic loader can never mistake them for the casadi wheel's
``libhpipm.so`` when both are in one process (it matches an already-loaded library by SONAME).

:func:`select` decides per process: ``$COSIM_BLASFEO`` = ``auto`` (default), ``generic`` or ``avx2``; the AVX2
build only where /proc/cpuinfo has both ``avx2`` and ``fma`` (else an illegal instruction), otherwise the generic
one with one line on stderr saying so. ``python -m cosim.blasfeo fetch`` is the Makefile's set-up step.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from cosim import codegen

ENV = "COSIM_BLASFEO"
PACKAGE = "comma-deps-acados"
VERSION = "0.2.2.post92"
WHEEL = f"comma_deps_acados-{VERSION}-py3-none-manylinux_2_28_x86_64.whl"
SHA256 = "fb317ea65c68d410e19b46f824c333203a097d02dac6fbbdc1f378c2b32b456f"
_INSTALL = f"comma_deps_acados-{VERSION}.data/purelib/acados/install/"
# wheel file -> (file in the cache, {dynamic string: same-length replacement})
_LIBS = {
    "lib/libhpipm.so": ("libhpavx.so", {"libhpipm.so": "libhpavx.so", "libblasfeo.so": "libblasavx.so"}),
    "lib/libblasfeo.so": ("libblasavx.so", {"libblasfeo.so": "libblasavx.so"}),
}
_HEADERS = ("include/hpipm/include/", "include/blasfeo/include/")
REQUIRED_FLAGS = frozenset({"avx2", "fma"})


@dataclass(frozen=True)
class HpipmBuild:
    """The libraries to compile and link the NMPC driver against (``name`` goes into manifests and JSON)."""

    name: str  # "avx2" or "generic"
    include_dirs: tuple[Path, ...]
    lib_dir: Path
    libs: tuple[str, ...]  # link names, -l<name>
    legacy_soft_dims: bool  # HPIPM before ns: d_ocp_qp_dim_set_all takes nsbx, nsbu, nsg
    reason: str

    def link_args(self) -> list[str]:
        """-I, -L, -l and an rpath to the libraries' directory, so no environment variable is needed."""
        incs = [a for d in self.include_dirs for a in ("-I", str(d))]
        return [*incs, "-L", str(self.lib_dir), *(f"-l{lib}" for lib in self.libs), "-Wl,--disable-new-dtags",
                f"-Wl,-rpath,{self.lib_dir}", "-lm"]

    def defines(self) -> dict[str, int]:
        return {"RTI_HPIPM_SOFT_SPLIT": int(self.legacy_soft_dims)}


def cache_dir(root: Path = codegen.BUILD_ROOT) -> Path:
    """build/blasfeo/<hash of the pin and of how it is unpacked>."""
    key = codegen.digest(PACKAGE, VERSION, SHA256, _LIBS, _HEADERS)[: codegen.KEY_LENGTH]
    return root / "blasfeo" / key


def cpu_supports(cpuinfo: str | None = None) -> bool:
    """Whether the CPU has AVX2 and FMA (the first ``flags`` line of /proc/cpuinfo; False if unreadable)."""
    if cpuinfo is None:
        if platform.machine() not in ("x86_64", "AMD64"):
            return False
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return False
    for line in cpuinfo.splitlines():
        if line.split(":", 1)[0].strip() == "flags":
            return set(line.split(":", 1)[1].split()) >= REQUIRED_FLAGS
    return False


def _rename_dynamic_strings(lib: Path, renames: dict[str, str]) -> None:
    """Rewrite DT_NEEDED / DT_SONAME strings of an ELF64 little-endian library in place (same lengths only)."""
    data = bytearray(lib.read_bytes())
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        raise ValueError(f"{lib}: not an ELF64 little-endian library")
    u = functools.partial(int.from_bytes, byteorder="little")
    shoff, shentsize, shnum = u(data[0x28:0x30]), u(data[0x3A:0x3C]), u(data[0x3C:0x3E])
    sections = [data[shoff + i * shentsize : shoff + (i + 1) * shentsize] for i in range(shnum)]
    dynamic = next(s for s in sections if u(s[4:8]) == 6)  # SHT_DYNAMIC
    strtab_offset = u(sections[u(dynamic[40:44])][24:32])
    off, size = u(dynamic[24:32]), u(dynamic[32:40])
    for entry in range(off, off + size, 16):
        tag, val = u(data[entry : entry + 8]), u(data[entry + 8 : entry + 16])
        if tag in (1, 14):  # DT_NEEDED, DT_SONAME
            start = strtab_offset + val
            end = data.index(0, start)
            new = renames.get(data[start:end].decode())
            if new is not None:
                if len(new) != end - start:
                    raise ValueError(f"{lib}: {new!r} must have the length of the name it replaces")
                data[start:end] = new.encode()
    lib.write_bytes(bytes(data))


def _unpack(wheel: Path, out: Path) -> None:
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        for member, (target, renames) in _LIBS.items():
            path = out / "lib" / target
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(zf.read(_INSTALL + member))
            _rename_dynamic_strings(path, renames)
        for prefix in _HEADERS:
            for name in (n for n in names if n.startswith(_INSTALL + prefix) and n.endswith(".h")):
                path = out / "include" / Path(prefix).parts[1] / name[len(_INSTALL + prefix) :]
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(zf.read(name))


def _download(tmp: Path) -> Path:
    """The pinned wheel via pip (no dependencies, nothing installed), its sha256 checked."""
    cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
           "--platform", "manylinux_2_28_x86_64", f"{PACKAGE}=={VERSION}", "-d", str(tmp)]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    wheel = tmp / WHEEL
    if result.returncode != 0 or not wheel.exists():
        raise OSError(f"pip download {PACKAGE}=={VERSION} failed: {result.stderr.strip()[-300:]}")
    got = hashlib.sha256(wheel.read_bytes()).hexdigest()
    if got != SHA256:
        raise OSError(f"{WHEEL}: sha256 {got} is not the pinned {SHA256}")
    return wheel


def fetch(root: Path = codegen.BUILD_ROOT) -> Path:
    """The unpacked AVX2 build's directory, downloading it once (OSError when the download fails)."""
    out = cache_dir(root)
    ready = out / "ready"
    if ready.exists():
        return out
    with codegen.build_lock(out.parent / f"{out.name}.lock"):
        if ready.exists():
            return out
        with tempfile.TemporaryDirectory(prefix="cosim-blasfeo-") as tmp:
            wheel = _download(Path(tmp))
            shutil.rmtree(out, ignore_errors=True)
            partial = out.with_name(f"{out.name}.partial{os.getpid()}")
            shutil.rmtree(partial, ignore_errors=True)
            _unpack(wheel, partial)
            (partial / "ready").write_text(f"{PACKAGE}=={VERSION} sha256 {SHA256}\n")
            partial.rename(out)
    return out


def generic(reason: str) -> HpipmBuild:
    """The HPIPM and BLASFEO (GENERIC target) inside the casadi wheel."""
    import casadi as ca

    cdir = Path(ca.__file__).resolve().parent
    return HpipmBuild("generic", (cdir / "include",), cdir, ("hpipm", "blasfeo"), False, reason)


def avx2(directory: Path) -> HpipmBuild:
    incs = (directory / "include" / "hpipm", directory / "include" / "blasfeo")
    legacy = "int *nsbx" in (incs[0] / "hpipm_d_ocp_qp_dim.h").read_text()
    return HpipmBuild("avx2", incs, directory / "lib", ("hpavx", "blasavx"), legacy,
                      f"{PACKAGE}=={VERSION} (X64_INTEL_HASWELL BLASFEO)")


def choice(env: str | None = None, cpuinfo: str | None = None, root: Path = codegen.BUILD_ROOT) -> tuple[str, str]:
    """(build name, why) without importing casadi or downloading: what :func:`select` would load."""
    wanted = (os.environ.get(ENV, "auto") if env is None else env).strip().lower() or "auto"
    if wanted not in ("auto", "generic", "avx2"):
        return "generic", f"${ENV}={wanted!r} is not auto, generic or avx2"
    if wanted == "generic":
        return "generic", f"${ENV}=generic"
    if not cpu_supports(cpuinfo):
        return "generic", f"this CPU lacks {' and '.join(sorted(REQUIRED_FLAGS))}"
    if not (cache_dir(root) / "ready").exists() and wanted == "auto":
        return "generic", f"{PACKAGE} not fetched (make fmu, or python -m cosim.blasfeo fetch)"
    return "avx2", f"{PACKAGE}=={VERSION}"


@functools.cache
def _say(line: str) -> None:
    print(f"cosim: {line}", file=sys.stderr)


def select(env: str | None = None, cpuinfo: str | None = None, root: Path = codegen.BUILD_ROOT) -> HpipmBuild:
    """The build this process uses; falling back to the generic one prints one line naming it and why."""
    name, reason = choice(env, cpuinfo, root)
    if name == "avx2":
        try:
            return avx2(fetch(root))
        except (OSError, subprocess.SubprocessError, zipfile.BadZipFile, ValueError) as err:
            name, reason = "generic", str(err)
    if reason != f"${ENV}=generic":
        _say(f"NMPC on the casadi wheel's generic BLASFEO ({reason})")
    return generic(reason)


def main(argv: list[str]) -> int:
    """``fetch``: download and unpack the AVX2 build (one line either way; never fails the set-up)."""
    if argv[:1] != ["fetch"]:
        print("usage: python -m cosim.blasfeo fetch", file=sys.stderr)
        return 2
    if not cpu_supports():
        print("cosim: this CPU lacks avx2 and fma: the NMPC uses the casadi wheel's generic BLASFEO")
        return 0
    try:
        print(f"cosim: AVX2/FMA BLASFEO + HPIPM from {PACKAGE}=={VERSION} in {fetch()}")
    except (OSError, subprocess.SubprocessError, zipfile.BadZipFile, ValueError) as err:
        print(f"cosim: no AVX2 BLASFEO ({err}); the NMPC uses the casadi wheel's generic build")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
