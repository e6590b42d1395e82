"""Build the plant FMUs (FMI 2.0 and FMI 3.0 Co-Simulation) from the CasADi physics, cached by a hash of inputs.

Steps: generate C for the plant Functions (``cosim.physics.plant``), generate the variable tables
(``mr_layout.h/.c``) and both model descriptions from the same variable list, compile the model and the
version-neutral core once, link them with the generic FMI 2 and FMI 3 layers in ``fmus/src`` (our C with
warnings as errors, only FMI symbols exported), and zip binary + sources. Both FMUs are rebuilt only when the
hash of everything that goes into them changes (sources, CasADi and compiler versions, flags).
"""

from __future__ import annotations

import platform
import re
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path

from cosim import codegen
from cosim.config.vehicle import default_vehicle_path
from cosim.fmu.description import (
    MODEL_IDENTIFIER,
    fmi2_description,
    fmi3_build_description,
    fmi3_description,
    fmi3_tables,
)
from cosim.fmu.prng import ziggurat_tables
from cosim.fmu.specialize import ROTOR_VARIANTS, step_variant
from cosim.fmu.variables import VARIABLES, Variable
from cosim.physics.params import MAX_ROTORS, MAX_WALLS, N_PARAMS, PARAM_INDEX
from cosim.physics.plant import N_PROXIMITY, N_SENSOR_NOISE, NU, NW, NX, build_functions

REPO_ROOT = Path(__file__).resolve().parents[2]
C_SOURCE_DIR = REPO_ROOT / "fmus" / "src"
DEFAULT_OUTPUT = REPO_ROOT / "fmus" / "build" / f"{MODEL_IDENTIFIER}.fmu"
# Hidden by default: only the FMI functions (marked by the FMI headers' FMI2_Export) leave the binary.
OUR_CFLAGS = ["-O2", "-std=c99", "-fPIC", "-fno-math-errno", "-fvisibility=hidden", "-Wall", "-Wextra", "-Werror"]
# CasADi's code as C89: its casadi_fmin / casadi_fmax then take their pre-C99 branch, a comparison, instead of a
# libm call (~180 per tick, each spilling the live SSE registers): ~3 % of a tick. Both give the same result for
# finite operands and for a NaN first operand (a NaN command saturates to force_min either way).
GENERATED_CFLAGS = ["-O2", "-std=c89", "-fPIC", "-fno-math-errno", "-fvisibility=hidden", "-w"]


class FmuBuildError(RuntimeError):
    """The FMU could not be built (compiler missing or failing); the message carries the compiler output."""


def _fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


def _compiler() -> str:
    try:
        return codegen.compiler()
    except codegen.CodegenError as exc:
        raise FmuBuildError(str(exc)) from None


def inputs_hash() -> str:
    """sha256 over every input of the build, so a cached FMU is reused exactly when it would be identical."""
    sources = sorted((REPO_ROOT / "cosim" / "physics").rglob("*.py"))
    sources += sorted((REPO_ROOT / "cosim" / "config").rglob("*.py"))
    generators = ("build.py", "variables.py", "units.py", "description.py", "documentation.py",
                  "specialize.py", "prng.py")
    sources += [Path(__file__).with_name(f) for f in generators]
    sources += [default_vehicle_path()]
    sources += sorted(C_SOURCE_DIR.glob("*.[ch]"))
    _compiler()
    return codegen.digest(codegen.file_digest(sources, REPO_ROOT), codegen.toolchain(), OUR_CFLAGS, GENERATED_CFLAGS)


# --- generated C tables ------------------------------------------------------------------------------------
def _c_array(ctype: str, name: str, values: list[str]) -> tuple[str, str]:
    decl = f"extern const {ctype} {name}[{len(values)}];"
    body = ",\n    ".join(", ".join(values[k : k + 8]) for k in range(0, len(values), 8))
    return decl, f"const {ctype} {name}[{len(values)}] = {{\n    {body}\n}};"


def _c_double(x: float) -> str:
    return repr(float(x))


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


SET_NEVER, SET_BEFORE_INIT, SET_ALWAYS = 0, 1, 2


def _settable(v: Variable) -> int:
    if v.causality == "output":
        return SET_NEVER
    if v.causality == "input" or v.variability == "tunable":
        return SET_ALWAYS
    return SET_BEFORE_INIT


def layout_sources(guid: str, n_derived: int) -> tuple[str, str]:
    """(mr_layout.h, mr_layout.c): sizes, value-reference constants and per-variable tables for the C layer."""
    by_type: dict[str, list[Variable]] = {"Real": [], "Integer": [], "Boolean": []}
    for v in VARIABLES:
        by_type[v.type].append(v)
    reals, ints, bools = by_type["Real"], by_type["Integer"], by_type["Boolean"]
    real_vr = {v.name: v.vr for v in reals}
    int_vr = {v.name: v.vr for v in ints}
    first = {c: next(v.vr for v in reals if v.causality == c) for c in ("input", "output")}
    meas0 = next(v.vr for v in reals if v.name.startswith("meas_"))

    defines = {
        "MR_GUID": _c_string(guid),
        "MR_NREAL": len(reals), "MR_NINT": len(ints), "MR_NBOOL": len(bools), "MR_NP": N_PARAMS,
        "MR_NX": NX, "MR_ND": n_derived, "MR_NPROX": N_PROXIMITY, "MR_NU": NU, "MR_NW": NW, "MR_NNOISE": N_SENSOR_NOISE,
        "MR_MAX_ROTORS": MAX_ROTORS, "MR_MAX_WALLS": MAX_WALLS,
        "MR_VR_INPUT0": first["input"], "MR_VR_OUTPUT0": first["output"], "MR_VR_MEAS0": meas0,
        "MR_VR_INITIAL0": real_vr["initial.px"], "MR_VR_INITIAL_QW": real_vr["initial.qw"],
        "MR_VR_STEP_MAX": real_vr["solver_step_max"],
        "MR_VR_FORCE_MIN": real_vr["force_min"], "MR_VR_FORCE_MAX": real_vr["force_max"],
        "MR_VRI_N_ROTORS": int_vr["n_rotors"], "MR_VRI_N_WALLS": int_vr["n_walls"], "MR_VRI_SEED": int_vr["seed"],
        "MR3_NVR": len(fmi3_tables()["mr3_kind"]),
        "MR_STEP_VARIANTS(X)": " ".join(f"X({n})" for n in ROTOR_VARIANTS),
        "MR_SET_NEVER": SET_NEVER, "MR_SET_BEFORE_INIT": SET_BEFORE_INIT, "MR_SET_ALWAYS": SET_ALWAYS,
    }
    for c in ("xx", "yy", "zz", "xy", "xz", "yz"):
        defines[f"MR_VR_INERTIA_{c.upper()}"] = real_vr[f"inertia.{c}"]
    assert all(v.causality == "parameter" for v in reals if v.vr < first["input"])
    arrays = _layout_tables(reals, ints, bools, real_vr)
    header = ["/* Generated by cosim.fmu.build from cosim/physics/params.py: do not edit. */",
              "#ifndef MR_LAYOUT_H", "#define MR_LAYOUT_H", ""]
    header += [f"#define {k} {v}" for k, v in defines.items()]
    header += [""] + [decl for decl, _ in arrays] + ["", "#endif", ""]
    source = ["/* Generated by cosim.fmu.build: do not edit. */", '#include "mr_layout.h"', ""]
    source += [body for _, body in arrays] + [""]
    return "\n".join(header), "\n".join(source)


def _layout_tables(reals: list[Variable], ints: list[Variable], bools: list[Variable], real_vr: dict[str, int]
                   ) -> list[tuple[str, str]]:
    """(declaration, definition) of every per-variable C table, and the ziggurat's layer tables."""

    def spec_field(v: Variable, field: str, default: str) -> str:
        s = v.spec
        if s is None:
            return default
        value = getattr(s, field)
        if field in ("min", "max"):
            return default if value is None else _c_double(value)
        if field in ("rotor", "wall"):
            return "0" if value is None else str(value)
        return "1" if value else "0"

    rotors, walls = range(1, MAX_ROTORS + 1), range(1, MAX_WALLS + 1)
    return [
        _c_array("char *", "mr_real_names", [_c_string(v.name) for v in reals]),
        _c_array("char *", "mr_int_names", [_c_string(v.name) for v in ints]),
        _c_array("char *", "mr_bool_names", [_c_string(v.name) for v in bools]),
        _c_array("double", "mr_real_start", [_c_double(v.start if v.start is not None else 0.0) for v in reals]),
        _c_array("int", "mr_int_start", [str(int(v.start or 0)) for v in ints]),
        _c_array("int", "mr_bool_start", [str(int(v.start or 0)) for v in bools]),
        _c_array("signed char", "mr_real_settable", [str(_settable(v)) for v in reals]),
        _c_array("signed char", "mr_int_settable", [str(_settable(v)) for v in ints]),
        _c_array("signed char", "mr_bool_settable", [str(_settable(v)) for v in bools]),
        _c_array("int", "mr_real_p", [str(v.p_index) for v in reals]),
        _c_array("int", "mr_bool_p", [str(v.p_index) for v in bools]),
        _c_array("double", "mr_real_min", [spec_field(v, "min", "0.0") for v in reals]),
        _c_array("double", "mr_real_max", [spec_field(v, "max", "0.0") for v in reals]),
        _c_array("signed char", "mr_real_has_min",
                 ["1" if v.spec is not None and v.spec.min is not None else "0" for v in reals]),
        _c_array("signed char", "mr_real_has_max",
                 ["1" if v.spec is not None and v.spec.max is not None else "0" for v in reals]),
        _c_array("signed char", "mr_real_min_excl", [spec_field(v, "min_exclusive", "0") for v in reals]),
        _c_array("int", "mr_real_rotor", [spec_field(v, "rotor", "0") for v in reals]),
        _c_array("int", "mr_real_wall", [spec_field(v, "wall", "0") for v in reals]),
        _c_array("int", "mr_rotor_active_p", [str(PARAM_INDEX[f"rotor[{i}].active"]) for i in rotors]),
        _c_array("int", "mr_wall_active_p", [str(PARAM_INDEX[f"wall[{j}].active"]) for j in walls]),
        _c_array("unsigned", "mr_rotor_axis_vr", [str(real_vr[f"rotor[{i}].axis.x"]) for i in rotors]),
        _c_array("unsigned", "mr_rotor_spin_vr", [str(real_vr[f"rotor[{i}].spin"]) for i in rotors]),
        _c_array("unsigned", "mr_wall_normal_vr", [str(real_vr[f"wall[{j}].normal.x"]) for j in walls]),
        _c_array("unsigned", "mr_identity", [str(k) for k in range(len(reals))]),
        *[_c_array("int", name, values) for name, values in fmi3_tables().items()],
        *[_c_array("double", name, [_c_double(v) for v in values])
          for name, values in zip(("mr_zig_x", "mr_zig_ratio"), ziggurat_tables())],
    ]


# --- build -------------------------------------------------------------------------------------------------
CORE_UNITS = ["core.c", "model.c", "mr_layout.c", "mr_model.c"]
LAYERS = {2: ["fmi2_layer.c"], 3: ["fmi3_layer.c", "fmi3_unsupported.c"]}


def _generate(src: Path, guid: str) -> None:
    """Write every C source into ``src``."""
    functions = build_functions()
    variants = [step_variant(functions, n) for n in ROTOR_VARIANTS]
    model = codegen.generate_c([*functions.values(), *variants], src, "mr_model", with_header=True)
    model.write_text(_with_clones(model.read_text()))
    header, table = layout_sources(guid, functions["mr_derive"].size1_out(0))
    (src / "mr_layout.h").write_text(header)
    (src / "mr_layout.c").write_text(table)
    for f in C_SOURCE_DIR.glob("*.[ch]"):
        shutil.copy2(f, src / f.name)


def _with_clones(source: str) -> str:
    """The generated model with its function bodies marked MR_CLONES (fmus/src/mr_clones.h says why)."""
    marked, n = re.subn(r"^static int (casadi_f\d+)\(", r"MR_CLONES static int \1(", source, flags=re.MULTILINE)
    if n == 0:
        raise FmuBuildError("no CasADi function body found in the generated mr_model.c")
    return '#include "mr_clones.h"\n' + marked


def _run(cmd: list[str], what: str) -> None:
    result = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise FmuBuildError(f"{what} failed:\n{' '.join(cmd)}\n{result.stderr}")


def _compile(src: Path, binaries: dict[int, Path]) -> None:
    """Compile the model and core once, then link one binary per FMI version with its layer."""
    cc = _compiler()
    include = ["-I", str(src), "-I", str(_fmi_headers())]
    objects: dict[str, str] = {}
    for unit in CORE_UNITS + [u for layer in LAYERS.values() for u in layer]:
        flags = GENERATED_CFLAGS if unit == "mr_model.c" else OUR_CFLAGS
        obj = src / (unit[:-2] + ".o")
        _run([cc, *flags, *include, "-c", str(src / unit), "-o", str(obj)], f"compiling {unit}")
        objects[unit] = str(obj)
    for version, binary in binaries.items():
        binary.parent.mkdir(parents=True, exist_ok=True)
        units = CORE_UNITS + LAYERS[version]
        _run([cc, "-shared", "-o", str(binary), *(objects[u] for u in units), "-lm"], f"linking FMI {version}")


def _platform_dir() -> str:
    if sys.platform.startswith("linux"):
        return "linux64" if sys.maxsize > 2**32 else "linux32"
    if sys.platform == "darwin":
        return "darwin64"
    return "win64"


def _platform_tuple() -> str:
    """FMI 3 platform directory, e.g. ``x86_64-linux``."""
    system = {"linux": "linux", "darwin": "darwin", "win32": "windows"}.get(sys.platform, sys.platform)
    return f"{platform.machine().lower().replace('amd64', 'x86_64')}-{system}"


def _shared_suffix() -> str:
    return {"darwin": ".dylib", "win32": ".dll"}.get(sys.platform, ".so")


def fmi3_path(output: Path = DEFAULT_OUTPUT) -> Path:
    """Where the FMI 3.0 FMU lies beside the FMI 2.0 one (same build, same hash)."""
    return output.with_name(output.stem + "-fmi3.fmu")


def _package(output: Path, description: str, binary: Path, binary_name: str, src: Path, extra: dict[str, str]) -> None:
    partial = output.with_suffix(".fmu.partial")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", description)
        z.write(binary, binary_name)
        for f in sorted(src.iterdir()):
            if f.suffix in (".c", ".h"):
                z.write(f, f"sources/{f.name}")
        for name, text in extra.items():
            z.writestr(name, text)
    partial.replace(output)  # atomic: a concurrent reader never sees half an FMU


def build_fmu(output: Path = DEFAULT_OUTPUT) -> Path:
    """Generate, compile and package both FMUs (``output`` and :func:`fmi3_path`); always rebuilds."""
    from cosim.fmu.documentation import index_html

    digest = inputs_hash()
    guid = "{" + str(uuid.UUID(digest[:32])) + "}"
    name = MODEL_IDENTIFIER + _shared_suffix()
    with tempfile.TemporaryDirectory(prefix="cosim-fmu-") as tmp:
        root = Path(tmp)
        src = root / "sources"
        src.mkdir()
        _generate(src, guid)
        binaries = {2: root / "fmi2" / name, 3: root / "fmi3" / name}
        _compile(src, binaries)
        output.parent.mkdir(parents=True, exist_ok=True)
        docs = {"documentation/index.html": index_html()}
        _package(output, fmi2_description(guid, CORE_UNITS + LAYERS[2]), binaries[2],
                 f"binaries/{_platform_dir()}/{name}", src, docs)
        build3 = {"sources/buildDescription.xml": fmi3_build_description(CORE_UNITS + LAYERS[3])}
        _package(fmi3_path(output), fmi3_description(guid), binaries[3], f"binaries/{_platform_tuple()}/{name}",
                 src, docs | build3)
    _stamp(output).write_text(digest + "\n")
    return output


def _stamp(output: Path) -> Path:
    return output.with_name(output.name + ".inputs-sha256")


def ensure_fmu(output: Path = DEFAULT_OUTPUT, force: bool = False) -> tuple[Path, bool]:
    """The FMI 2.0 FMU at ``output`` (the FMI 3.0 one beside it), rebuilt only if their inputs changed.
    Returns (path, rebuilt)."""
    stamp = _stamp(output)
    fresh = output.exists() and fmi3_path(output).exists() and stamp.exists()
    if not force and fresh and stamp.read_text().strip() == inputs_hash():
        return output, False
    return build_fmu(output), True


def _main() -> None:
    path, rebuilt = ensure_fmu(force="--force" in sys.argv)
    print(f"{'built' if rebuilt else 'up to date'}: {path}")


if __name__ == "__main__":
    _main()
