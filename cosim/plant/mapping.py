"""The plant mapping: which FMU variables the master reads and writes, from a small TOML file next to the FMU.

The kernel knows only the wire format's pose (p, q, v, w) and rotor commands; everything plant-specific (the
FMU's variable names, what else a tick records) is named here and checked against the model description, so
any co-simulation FMU can be stepped without code changes (see ``mappings/Multirotor.toml``).
"""

from __future__ import annotations

import fnmatch
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmpy import read_model_description

from cosim.config.errors import ConfigError
from cosim.plant.protocol import POSE_NAMES

MAPPINGS_DIR = Path(__file__).resolve().parent / "mappings"


@dataclass(frozen=True)
class ModelVariables:
    """The model description's interface: names by causality and their start values."""

    model_name: str
    inputs: list[str]
    outputs: list[str]
    parameters: list[str]
    start: dict[str, float | None]

    @classmethod
    def read(cls, fmu: Path) -> ModelVariables:
        md = read_model_description(str(fmu))
        by: dict[str, list[str]] = {"input": [], "output": [], "parameter": []}
        start: dict[str, float | None] = {}
        for v in md.modelVariables:
            real = v.type in ("Real", "Float64")
            # An FMI 3 array a of n is named a[1]..a[n], as FMI 2 names them (FmiInstance steps either).
            names = [f"{v.name}[{k}]" for k in range(1, int(v.dimensions[0].start) + 1)] if v.dimensions else [v.name]
            starts = str(v.start).split() if v.start is not None and real else [None] * len(names)
            for name, value in zip(names, starts, strict=True):
                if v.causality in by:
                    by[v.causality].append(name)
                start[name] = float(value) if value is not None else None
        return cls(md.modelName, by["input"], by["output"], by["parameter"], start)


@dataclass(frozen=True)
class PlantMapping:
    """Resolved against one FMU: output names for the measured and true pose (None: default), the command
    inputs per rotor (or one input taking their sum), and recorded outputs with their column names."""

    kind: str
    state: list[str | None]
    true_state: list[str | None]
    rotor_inputs: list[str]
    total_input: str | None
    record_outputs: list[str]
    record_columns: list[str]
    parameters: dict[str, float]


def mapping_path(fmu: Path, model_name: str) -> Path:
    """``<fmu>.mapping.toml`` beside the FMU if there is one, else the packaged mapping for its model name."""
    beside = fmu.with_suffix(".mapping.toml")
    return beside if beside.exists() else MAPPINGS_DIR / f"{model_name}.toml"


def _pose(table: Any, where: str, outputs: set[str]) -> list[str | None]:
    if not isinstance(table, dict) or not set(table) <= set(POSE_NAMES):
        extra = sorted(set(table) - set(POSE_NAMES)) if isinstance(table, dict) else table
        raise ConfigError(f"must be a table with keys among {POSE_NAMES} (got {extra!r})", field=where)
    for key, name in table.items():
        if name not in outputs:
            raise ConfigError(f"{name!r} is not an output of the FMU", field=f"{where}.{key}")
    return [table.get(p) for p in POSE_NAMES]


def load_mapping(path: Path, variables: ModelVariables, n_rotors: int) -> PlantMapping:
    """Read and check a mapping file against the FMU's variables; errors name the file and field."""
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise ConfigError(f"cannot read plant mapping: {err}", path=path) from None
    outputs, inputs = set(variables.outputs), set(variables.inputs)
    try:
        state = _pose(data.get("state", {}), "state", outputs)
        true_state = _pose(data.get("true_state", data.get("state", {})), "true_state", outputs)
        commands = data.get("commands", {})
        rotor_inputs: list[str] = []
        total = commands.get("total")
        if "rotor" in commands:
            rotor_inputs = [commands["rotor"].format(i=i) for i in range(1, n_rotors + 1)]
            more = commands["rotor"].format(i=n_rotors + 1)
            while more in inputs:  # the FMU's spare rotor inputs: held at 0
                rotor_inputs.append(more)
                more = commands["rotor"].format(i=len(rotor_inputs) + 1)
        bad = [n for n in [*rotor_inputs, *([total] if total else [])] if n not in inputs]
        if bad or not (rotor_inputs or total):
            raise ConfigError(f"needs 'rotor' (a pattern with {{i}}) or 'total' naming FMU inputs (not inputs: "
                              f"{bad})", field="commands")
        record = data.get("record", {})
        outs, cols = [], []
        if "rotor" in record:
            outs += [record["rotor"].format(i=i) for i in range(1, n_rotors + 1)]
            cols += list(outs)
        patterns, exclude = record.get("outputs", []), record.get("exclude", [])
        for name in variables.outputs:
            if any(fnmatch.fnmatchcase(name, p) for p in patterns) and not any(
                    fnmatch.fnmatchcase(name, p) for p in exclude):
                outs.append(name)
                cols.append(name.replace(".", "_"))
        missing = [n for n in outs if n not in outputs]
        if missing:
            raise ConfigError(f"{missing[:3]} are not outputs of the FMU", field="record")
        params = {str(k): float(v) for k, v in data.get("parameters", {}).items()}
        unknown = [k for k in params if k not in variables.start]
        if unknown:
            raise ConfigError(f"{unknown[:3]} are not variables of the FMU", field="parameters")
    except ConfigError as err:
        raise ConfigError(err.message, field=err.field, path=path) from None
    return PlantMapping(str(data.get("kind", "generic")), state, true_state, rotor_inputs, total, outs, cols,
                        params)
