"""One code-generation + build cache for every compiled CasADi function (the FMU's C, the NMPC's RTI step and
the GP terms inside it): generate, key, build once, load — acados_template's separate steps.

A build is keyed by a hash of its inputs: the CasADi Functions as CasADi serialises them (the expression
graph, not the Python that built it), the code that turns them into C (its module's source, patches
included), the hand-written sources, the flags, and the compiler's and CasADi's versions. Moving or
rewriting physics code that builds the same expression keeps the key, so nothing is recompiled.
Builds live in ``build/<kind>/<key>/`` (shared by every checkout through the ``build`` link); one process
builds a key while the others wait on a lock, and every artifact is written to a temporary name and renamed,
so a reader never sees half a library.

Two entry points: :func:`cached_library` (the NMPC's RTI step, GP terms included: generated only on a miss)
and :func:`file_digest` + :func:`toolchain` for a build keyed by its source files (the FMU, checked at every
master start without building its Functions).
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import json
import os
import platform
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path

import casadi as ca

REPO_ROOT = Path(__file__).resolve().parents[1]
BUILD_ROOT = REPO_ROOT / "build"
KEY_LENGTH = 16


class CodegenError(RuntimeError):
    """Generated code could not be compiled (compiler missing or failing); the message has the compiler output."""


def compiler() -> str:
    """The C compiler: ``$CC`` or gcc."""
    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        raise CodegenError(f"C compiler {cc!r} not found (set CC or install gcc)")
    return cc


@functools.cache
def _compiler_version(cc: str) -> str:
    return subprocess.run([cc, "--version"], capture_output=True, text=True, check=False).stdout


def toolchain() -> str:
    """What besides the sources decides the binary: CasADi (headers, HPIPM, BLASFEO), the compiler, the CPU."""
    return f"casadi {ca.CasadiMeta.version()}|{_compiler_version(compiler())}|{platform.machine()}"


def digest(*parts: object) -> str:
    """sha256 over ``parts`` (bytes as they are, anything else as sorted JSON)."""
    h = hashlib.sha256()
    for part in parts:
        data = part if isinstance(part, bytes) else json.dumps(part, sort_keys=True, default=str).encode()
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def file_digest(paths: Iterable[Path], root: Path = REPO_ROOT) -> str:
    """sha256 over the files' paths (relative to ``root``) and contents."""
    h = hashlib.sha256()
    for path in paths:
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def generate_c(fns: ca.Function | Sequence[ca.Function], out: Path, name: str, with_header: bool) -> Path:
    """Write ``<name>.c`` (and ``<name>.h``) holding ``fns`` into ``out``; return the C file."""
    out.mkdir(parents=True, exist_ok=True)
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": with_header})
    for fn in [fns] if isinstance(fns, ca.Function) else fns:
        gen.add(fn)
    gen.generate(f"{out}/")
    return out / f"{name}.c"


def generate_sources(fns: ca.Function | Sequence[ca.Function], name: str, with_header: bool) -> dict[str, str]:
    """The generated C as text (file name -> source), so it can be patched and hashed before anything is built."""
    with tempfile.TemporaryDirectory(prefix="cosim-codegen-") as tmp:
        c_file = generate_c(fns, Path(tmp), name, with_header)
        return {p.name: p.read_text() for p in sorted(c_file.parent.iterdir())}


@contextmanager
def build_lock(out: Path) -> Iterator[None]:
    """Serialise builds of one directory across processes (a master starts several controllers at once)."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def build_once(artifact: Path, build: Callable[[], None]) -> Path:
    """Run ``build`` (which must write ``artifact``) unless it exists; one process builds, the others wait."""
    if not artifact.exists():
        with build_lock(artifact.parent):
            if not artifact.exists():
                build()
    return artifact


def compile_shared(sources: Sequence[Path], lib: Path, cflags: Sequence[str], args: Sequence[str] = ()) -> list[str]:
    """Compile and link ``sources`` into the shared library ``lib`` (atomic: a temporary name, then renamed).

    ``args`` come after the sources (include paths, defines, libraries). Returns the command, for the record.
    """
    tmp = lib.with_name(f"{lib.name}.partial{os.getpid()}")
    cmd = [compiler(), *cflags, *map(str, sources), "-o", str(tmp), *args]
    result = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise CodegenError(f"compiling {lib.name} failed:\n{' '.join(cmd)}\n{result.stderr[-4000:]}")
    tmp.replace(lib)
    return cmd


def function_key(*fns: ca.Function) -> str:
    """Hash of CasADi Functions as CasADi serialises them (deterministic, 2-100 ms): the expression graph itself,
    whatever Python code built it. Not the options of a plugin node inside an MX Function (a conic solver's
    tolerance serialises to the same bytes): a caller adds those to the key itself."""
    return digest(*(fn.serialize() for fn in fns))


def cached_library(kind: str, name: str, key: Sequence[object], generate: Callable[[], Mapping[str, str]],
                   cflags: Sequence[str], args: Sequence[str] = (), extra_files: Sequence[Path] = (),
                   note: object = None, root: Path = BUILD_ROOT) -> Path:
    """``root/kind/<hash>/<name>.so``, generated by ``generate()`` (file name -> C source) and compiled once.

    The hash covers ``key`` (the CasADi Functions through :func:`function_key` and the code that turns them
    into C, e.g. its module's source), the hand-written ``extra_files``, the flags and the toolchain; nothing
    is generated on a hit. ``note`` (any JSON) is written next to the library as ``key.json`` for a person
    reading the cache: what the build was for.
    """
    files = {p.name: p.read_bytes().hex() for p in extra_files}
    key_hash = digest(list(key), files, list(cflags), list(args), toolchain())[:KEY_LENGTH]
    out = root / kind / key_hash
    lib = out / f"{name}.so"

    def build() -> None:
        sources = generate()
        for file_name, text in sources.items():
            (out / file_name).write_text(text)
        c_files = [out / f for f in sources if f.endswith(".c")]
        cmd = compile_shared([*extra_files, *c_files], lib, cflags, ["-I", str(out), *args])
        record = {"key": key_hash, "command": cmd, "toolchain": toolchain(), "note": note}
        (out / "key.json").write_text(json.dumps(record, indent=2, default=str) + "\n")

    return build_once(lib, build)
