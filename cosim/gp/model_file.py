"""The one GP model file: safetensors tensors plus a JSON header with a schema version; loading runs no code.

A model file is data from elsewhere (another user, a download), so it must never be able to execute anything:
safetensors holds only raw little-endian arrays and a JSON table of their offsets, read without pickle. The
header (safetensors ``__metadata__["cosim_gp"]``, a JSON object) holds ``format`` = ``cosim-gp``, ``schema`` = 2,
the feature and target names, the vehicle it was trained for (its content hash), the nominal-model hash, the
training runs, sample counts, the held-out RMSE, and per output ``name``, ``outputscale``, ``noise``, ``mean``,
``used``. The tensors (float64): ``x_mean``, ``x_std`` (d,), ``y_std`` (o,) and per output k ``out{k}.Z`` (M, d),
``out{k}.alpha`` (M,), ``out{k}.lengthscale`` (d,), ``out{k}.var_matrix`` (M, M).

:func:`load_gp` refuses a missing, foreign, malformed, stale or mismatched file with one line naming the file and
field — a model must never be silently not loaded, nor half loaded. A file of the former pickle formats
(``torch.save``: ``cosim-gp/1``; identify's former JSON header + ``.pt`` weights) is refused unread with how
to re-train it.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from cosim.config.errors import ConfigError
from cosim.config.vehicle import Vehicle
from cosim.gp.model import FORMAT, SCHEMA, GPModel, OutputGP

#: The conventional extension of a GP model file.
SUFFIX = ".safetensors"
_META_KEY = "cosim_gp"
_REPO = Path(__file__).resolve().parents[2]
_OUTPUT_ARRAYS = ("Z", "alpha", "lengthscale", "var_matrix")
_OUTPUT_SCALARS = ("outputscale", "noise", "mean")


def vehicle_hash(vehicle: Vehicle) -> str:
    return hashlib.sha256(json.dumps(vehicle.model_dump(), sort_keys=True).encode()).hexdigest()[:16]


def nominal_model_hash() -> str:
    """Hash of the code defining the nominal model the residual was computed against (the physics source, which
    holds the NMPC's prediction model too)."""
    h = hashlib.sha256()
    for path in sorted((_REPO / "cosim" / "physics").rglob("*.py")):
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save_gp(model: GPModel, path: Path, vehicle: Vehicle, runs: list[Path], feature_set: str) -> None:
    """Write ``model`` (atomically: a partial file is renamed into place)."""
    from safetensors.numpy import save_file

    outputs = [{"name": o.name, "outputscale": float(o.outputscale), "noise": float(o.noise), "mean": float(o.mean),
                "used": bool(o.used)} for o in model.outputs]
    header = {**model.header, "format": FORMAT, "schema": SCHEMA, "feature_set": feature_set,
              "vehicle": vehicle.name, "vehicle_hash": vehicle_hash(vehicle),
              "nominal_model_hash": nominal_model_hash(), "training_runs": [str(r) for r in runs], "outputs": outputs}
    tensors = {"x_mean": model.x_mean, "x_std": model.x_std, "y_std": model.y_std}
    for k, o in enumerate(model.outputs):
        tensors.update({f"out{k}.{name}": getattr(o, name) for name in _OUTPUT_ARRAYS})
    tensors = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in tensors.items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    save_file(tensors, str(tmp), metadata={_META_KEY: json.dumps(header, allow_nan=False)})
    tmp.replace(path)


def _retrain_hint(path: Path) -> str:
    return f"re-train it: cosim train-gp RUN... -o {path.with_suffix(SUFFIX).name} (or cosim identify ... --gp)"


def _read(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The header and tensors of a safetensors file, or one-line ConfigErrors; old pickle formats unread."""
    from safetensors import SafetensorError, safe_open

    try:  # safetensors only parses a JSON table and copies raw arrays: nothing in the file can run
        with safe_open(str(path), framework="numpy") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 - safe_open has no __iter__
    except (SafetensorError, OSError, ValueError, TypeError) as exc:
        with path.open("rb") as fh:
            start = fh.read(64)
        if start[:2] in (b"\x80\x02", b"\x80\x03", b"\x80\x04", b"\x80\x05") or start[:4] == b"PK\x03\x04":
            raise ConfigError("an old GP model file (torch pickle, format cosim-gp/1), not loaded since a pickle "
                              f"can run code; {_retrain_hint(path)}", path=path, field="format") from None
        if start.lstrip()[:1] == b"{":
            raise ConfigError("a JSON file, not a GP model file (identify's former JSON header + .pt weights?); "
                              + _retrain_hint(path), path=path, field="format") from None
        first = (str(exc).splitlines() or [""])[0][:200]
        raise ConfigError(f"not a GP model file (safetensors: {first})", path=path) from None
    if _META_KEY not in meta:
        raise ConfigError(f"a safetensors file without a {_META_KEY!r} header: not a GP model file", path=path)

    def no_constants(name: str) -> Any:
        raise ValueError(f"{name} is not allowed")

    try:
        header = json.loads(meta[_META_KEY], parse_constant=no_constants)
    except ValueError as exc:
        raise ConfigError(f"header is not valid JSON ({exc})", path=path, field=_META_KEY) from None
    if not isinstance(header, dict):
        raise ConfigError("header must be a JSON object", path=path, field=_META_KEY)
    return header, tensors


def _names(header: dict[str, Any], key: str, path: Path) -> list[str]:
    names = header.get(key)
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        raise ConfigError("must be a non-empty list of names", path=path, field=key)
    return names


def _array(tensors: dict[str, np.ndarray], key: str, shape: tuple[int, ...], path: Path) -> np.ndarray:
    a = tensors.get(key)
    if a is None:
        raise ConfigError("tensor missing", path=path, field=key)
    if a.dtype != np.float64 or a.shape != shape:
        raise ConfigError(f"expected float64 {shape}, got {a.dtype} {a.shape}", path=path, field=key)
    if not np.all(np.isfinite(a)):
        raise ConfigError("not finite", path=path, field=key)
    return a


def _output(header: dict[str, Any], tensors: dict[str, np.ndarray], k: int, d: int, path: Path) -> OutputGP:
    meta = header["outputs"][k]
    where = f"outputs[{k}]"
    if not isinstance(meta, dict) or not isinstance(meta.get("name"), str) or not isinstance(meta.get("used"), bool):
        raise ConfigError("must be an object with a name and used", path=path, field=where)
    for key in _OUTPUT_SCALARS:
        v = meta.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError("must be a finite number", path=path, field=f"{where}.{key}")
    z = tensors.get(f"out{k}.Z")
    m = z.shape[0] if z is not None and z.ndim == 2 else 0
    if m < 1:
        raise ConfigError("tensor missing or not (M, d)", path=path, field=f"out{k}.Z")
    arrays = {name: _array(tensors, f"out{k}.{name}", shape, path)
              for name, shape in (("Z", (m, d)), ("alpha", (m,)), ("lengthscale", (d,)), ("var_matrix", (m, m)))}
    return OutputGP(meta["name"], arrays["Z"], arrays["alpha"], arrays["lengthscale"], float(meta["outputscale"]),
                    float(meta["noise"]), float(meta["mean"]), arrays["var_matrix"], meta["used"])


def load_gp(path: str | Path, vehicle: Vehicle | None = None, allow_stale: bool = False) -> GPModel:
    """Load a GP model file, refusing anything that would make the controller silently fly another model."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("GP model file not found", path=path)
    header, tensors = _read(path)
    if header.get("format") != FORMAT or header.get("schema") != SCHEMA:
        raise ConfigError(f"format {header.get('format')!r} schema {header.get('schema')!r}, expected {FORMAT!r} "
                          f"schema {SCHEMA}; {_retrain_hint(path)}", path=path, field="format")
    features, targets = _names(header, "features", path), _names(header, "targets", path)
    if not (isinstance(header.get("outputs"), list) and len(header["outputs"]) == len(targets)):
        raise ConfigError(f"must list one output per target ({len(targets)})", path=path, field="outputs")
    if vehicle is not None and header.get("vehicle_hash") != vehicle_hash(vehicle):
        raise ConfigError(f"trained for vehicle {header.get('vehicle')!r} with different parameters than "
                          f"{vehicle.name!r}: retrain with this vehicle", path=path, field="vehicle")
    if not allow_stale and header.get("nominal_model_hash") != nominal_model_hash():
        raise ConfigError("stale: trained against a different nominal model (the physics or NMPC model changed "
                          "since); retrain with cosim train-gp", path=path, field="nominal_model_hash")
    d, o = len(features), len(targets)
    outputs = [_output(header, tensors, k, d, path) for k in range(o)]
    x_std, y_std = _array(tensors, "x_std", (d,), path), _array(tensors, "y_std", (o,), path)
    if np.any(x_std <= 0) or np.any(y_std <= 0):
        raise ConfigError("scales must be > 0", path=path, field="x_std / y_std")
    return GPModel(header, outputs, _array(tensors, "x_mean", (d,), path), x_std, y_std)
