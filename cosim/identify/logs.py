"""Measured flight logs (DESIGN.md §3): read CSV / Parquet / a run directory, map foreign logs, validate.

A log is what the vehicle did (pose, body rates) and what it was told (commanded rotor forces). Our own run logs
(``runs/<id>/ticks.parquet``) already use the DESIGN.md names; a foreign log is read through a *mapping file*
(TOML, see :class:`LogMap`) that renames columns, converts the time unit, reorders the quaternion and turns
PWM + battery voltage into rotor forces — the data itself is never edited.

Every problem with the input raises :class:`~cosim.config.errors.ConfigError` naming the file and the column or
field, so the command line prints one line and exits with code 2.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from pydantic import BaseModel, ConfigDict, Field, StrictStr, field_validator

from cosim.config.errors import ConfigError
from cosim.config.loading import FiniteFloat, load_toml
from cosim.config.motor import coefficient_powers, polynomial_thrust
from cosim.config.vehicle import Vehicle

POSITION = ("px", "py", "pz")
QUATERNION = ("qw", "qx", "qy", "qz")
VELOCITY = ("vx", "vy", "vz")
RATES = ("wx", "wy", "wz")
EXTRAS = ("ax", "ay", "az", "vbat")
#: Time-unit factors to seconds.
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
MIN_SAMPLES = 50
_ROTOR_COLUMN = re.compile(r"^f([1-9][0-9]*)$")
_PWM_COLUMN = re.compile(r"^(pwm|rpm)[1-9][0-9]*$")
#: Suffixes read as CSV / Parquet tables; anything else is offered to the native readers first.
TABLE_SUFFIXES = (".parquet", ".pq", ".csv", ".txt", ".tsv")


def _known_target(name: str) -> bool:
    fixed = {"t", *POSITION, *QUATERNION, *VELOCITY, *RATES, *EXTRAS}
    return name in fixed or bool(_ROTOR_COLUMN.match(name) or _PWM_COLUMN.match(name))


class ThrustMap(BaseModel):
    """Rotor force from a normalised motor command u and battery voltage v: ``Σ c_ij u^i v^j`` (vendor fits).

    ``u = column / pwm_scale``, ``v = voltage column / voltage_scale``; where ``u <= off_below`` the motor is off
    (zero force: a polynomial fit is meaningless there); negative results are clipped to zero.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: Literal["pwm_polynomial"]
    #: One column per rotor, in DESIGN.md §2 numbering (rotor 1 first).
    pwm: Annotated[list[StrictStr], Field(min_length=1, max_length=8)]
    pwm_scale: FiniteFloat = 1.0
    voltage: StrictStr | None = None
    voltage_scale: FiniteFloat = 1.0
    #: ``c<i><j>`` multiplies u^i v^j.
    coefficients: dict[str, FiniteFloat]
    #: Unit of the polynomial's result.
    unit: Literal["N", "g", "kg"] = "N"
    off_below: FiniteFloat = 0.0

    @field_validator("coefficients")
    @classmethod
    def _coefficient_names(cls, v: dict[str, float]) -> dict[str, float]:
        for key in v:
            coefficient_powers(key)
        if not v:
            raise ValueError("at least one coefficient is needed")
        return v

    @field_validator("pwm_scale", "voltage_scale")
    @classmethod
    def _positive(cls, v: float) -> float:
        if not v > 0:
            raise ValueError(f"must be > 0 (got {v!r})")
        return v

    def forces(self, pwm: np.ndarray, voltage: np.ndarray | None) -> np.ndarray:
        """Rotor forces (N) for PWM columns (N, n) and an optional voltage column (N,)."""
        u = pwm / self.pwm_scale
        v = np.ones(len(u)) if voltage is None else voltage / self.voltage_scale
        out = np.asarray(polynomial_thrust(u, v[:, None], self.coefficients), dtype=float) + np.zeros_like(u)
        scale = {"N": 1.0, "g": 9.81e-3, "kg": 9.81}[self.unit]
        out = np.clip(out * scale, 0.0, None)
        out[u <= self.off_below] = 0.0
        return out


class LogMap(BaseModel):
    """How a foreign log's columns become DESIGN.md §3 columns. Unknown keys are errors (typos must not pass)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    #: DESIGN.md name -> the log's column, e.g. ``px = "x[m]"``, ``f1 = "u4[N]"``.
    columns: dict[str, StrictStr] = Field(default_factory=dict)
    #: Unit of the time column's values (whatever its header says).
    time_unit: Literal["s", "ms", "us", "ns"] = "s"
    #: The four quaternion columns in the order they are stored (alternative to renaming qw..qz).
    quaternion: Annotated[list[StrictStr], Field(min_length=4, max_length=4)] | None = None
    #: Component order of ``quaternion``: scalar first (wxyz) or scalar last (xyzw).
    quaternion_order: Literal["wxyz", "xyzw"] = "wxyz"
    #: Rotor forces from PWM (and battery voltage) instead of f1..fn columns.
    thrust: ThrustMap | None = None

    @field_validator("columns")
    @classmethod
    def _targets_known(cls, v: dict[str, str]) -> dict[str, str]:
        for key in v:
            if not _known_target(key):
                raise ValueError(f"unknown measured-log name {key!r} (known: t, px..pz, qw..qz, vx..vz, wx..wz, "
                                 "f1..fn, ax..az, vbat, pwm1.., rpm1..)")
        return v


def load_log_map(path: str | Path) -> LogMap:
    """Load and validate a mapping file (ConfigError naming the file and key on any problem)."""
    return load_toml(path, LogMap)


@dataclass(frozen=True)
class FlightLog:
    """A validated measured flight log in SI units and DESIGN.md conventions (quaternion w, x, y, z)."""

    path: Path
    t: np.ndarray  # (N,) s, strictly increasing
    p: np.ndarray  # (N, 3) world
    q: np.ndarray  # (N, 4) body -> world, unit, sign-continuous
    v: np.ndarray | None  # (N, 3) world, or None when the log has no velocity
    w: np.ndarray  # (N, 3) body rates
    f: np.ndarray  # (N, n) commanded rotor forces, N
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    #: (start, end) s of each stretch a signal did not cover (reported, never filled: identify excludes them).
    gaps: tuple[tuple[float, float], ...] = ()
    #: One line per choice made turning the file into this log (format, topics, alignment, presets, motor model).
    provenance: tuple[str, ...] = ()
    #: Doubts found on the way (numbering, hover thrust), shown with identify's warnings.
    warnings: tuple[str, ...] = ()

    @property
    def n_rotors(self) -> int:
        return int(self.f.shape[1])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True)
class _Table:
    """A log's columns by name, in file order, as Arrow or numpy arrays: a Parquet log is read without pandas (its
    import was 0.3 s of a 5 s ``cosim identify``); a CSV one through pandas' parser."""

    data: dict[str, Any]
    rows: int

    @property
    def columns(self) -> list[str]:
        return list(self.data)

    def __len__(self) -> int:
        return self.rows

    def __getitem__(self, name: str) -> Any:
        return self.data[name]


def _arrow(table: pa.Table, strip: bool = True) -> _Table:
    # A header line written as "# time[ms],x[m],..." gives a first column "# time[ms]": strip the comment mark.
    names = [str(c).lstrip("#").strip() if strip else str(c) for c in table.column_names]
    return _Table(dict(zip(names, table.columns)), table.num_rows)


def _read_table(path: Path) -> _Table:
    """A CSV or Parquet file, or a run directory (its ticks.parquet, or the parts after a hard kill)."""
    try:
        if path.is_dir():
            if (path / "ticks.parquet").exists() or (path / "ticks.parts").is_dir():
                from cosim.log import tick_table

                return _arrow(tick_table(path), strip=False)
            raise ConfigError("is a directory without ticks.parquet (not a run directory)", path=path)
        if not path.exists():
            raise ConfigError("file not found", path=path)
        suffix = path.suffix.lower()
        if suffix in (".parquet", ".pq"):
            _refuse_duplicates(pq.read_schema(path).names, path)
            with pq.ParquetFile(path) as file:  # not pq.read_table: its dataset layer imports pandas (0.3-0.45 s)
                return _arrow(file.read())
        if suffix in (".csv", ".txt", ".tsv"):
            import pandas as pd

            csv = {"sep": None if suffix == ".tsv" else ",", "engine": "python" if suffix == ".tsv" else "c"}
            # pandas renames a repeated header name to "px.1": the raw header line is checked first.
            _refuse_duplicates(pd.read_csv(path, header=None, nrows=1, dtype=str, keep_default_na=False,
                                           **csv).iloc[0].tolist(), path)
            df = pd.read_csv(path, **csv)
            return _Table({str(c).lstrip("#").strip(): df[c] for c in df.columns}, len(df))
        raise ConfigError(f"unsupported log format {suffix or '(no suffix)'!r} (expected .csv or .parquet)",
                          path=path)
    except ConfigError:
        raise
    except Exception as exc:  # pandas / pyarrow parse errors: one line, no traceback
        raise ConfigError(f"cannot read log ({type(exc).__name__}: {str(exc).splitlines()[0][:160]})",
                          path=path) from None


def arrow_numbers(column: pa.ChunkedArray) -> np.ndarray:
    """An Arrow column as numpy. Numbers without nulls through DLPack, chunk by chunk: ``to_numpy`` goes through
    pyarrow's pandas layer, and importing pandas was 0.3 s of the command; the rest through it (nulls: NaN)."""
    if column.null_count == 0 and (pa.types.is_floating(column.type) or pa.types.is_integer(column.type)):
        chunks = [np.from_dlpack(c) for c in column.chunks]
        return np.concatenate(chunks) if chunks else np.zeros(0)
    return np.asarray(column.to_numpy())


def _numeric(values: Any) -> np.ndarray:
    """A column as floats; what is not a number becomes NaN (as ``pandas.to_numeric(errors="coerce")``)."""
    array = arrow_numbers(values) if isinstance(values, pa.ChunkedArray) else np.asarray(values)
    if array.dtype.kind in "biuf":
        return array.astype(float)
    import pandas as pd  # text in a number column: pandas' parsing rules, as for a CSV log

    return np.asarray(pd.to_numeric(pd.Series(array), errors="coerce"), dtype=float)


def _refuse_duplicates(names: list[str], path: Path) -> None:
    """Two columns of one name: which one a mapping or the DESIGN.md name means is a guess, so refuse the log."""
    seen: set[str] = set()
    for name in (str(c).lstrip("#").strip() for c in names):
        if name in seen:
            raise ConfigError("duplicate column name (each column must be named once)", path=path, field=name)
        seen.add(name)


def _column(df: _Table, name: str, source: str, path: Path) -> np.ndarray:
    if source not in df.columns:
        shown = ", ".join(list(df.columns)[:12]) + (", ..." if len(df.columns) > 12 else "")
        label = source if source == name else f"{source} (for {name})"
        raise ConfigError(f"missing column (the log has: {shown})", path=path, field=label)
    try:
        values = _numeric(df[source])
    except Exception as exc:  # e.g. an Arrow type with no numbers in it: one line, no traceback
        raise ConfigError(f"not a number column ({type(exc).__name__})", path=path, field=source) from None
    bad = ~np.isfinite(values)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise ConfigError(f"{int(bad.sum())} row(s) are NaN, empty, infinite or not numbers (first at row {first})",
                          path=path, field=source)
    return values


def _rotor_columns(df: _Table, mapping: LogMap) -> list[str]:
    """Sources of f1..fn: renamed ones first, else the log's own f<i> columns; must be f1..fn without gaps."""
    renamed = {int(m.group(1)): src for k, src in mapping.columns.items() if (m := _ROTOR_COLUMN.match(k))}
    numbers = renamed or {int(m.group(1)): c for c in df.columns if (m := _ROTOR_COLUMN.match(str(c)))}
    if not numbers:
        return []
    n = max(numbers)
    missing = [i for i in range(1, n + 1) if i not in numbers]
    if missing:
        raise KeyError(f"f{missing[0]}")
    return [numbers[i] for i in range(1, n + 1)]


def _native(path: Path, mapping: object, vehicle: Vehicle | None, vehicle_path: str | Path | None) -> FlightLog | None:
    """A native flight log (ULog, DataFlash, bag, Crazyflie uSD) read and assembled; None for a table."""
    if not path.exists() or (path.is_file() and path.suffix.lower() in TABLE_SUFFIXES):
        return None
    if path.is_dir() and ((path / "ticks.parquet").exists() or (path / "ticks.parts").is_dir()):
        return None  # a run directory
    from cosim.identify.formats.sniff import NATIVE, detect_format, read_streams

    if detect_format(path) not in NATIVE:
        return None
    if mapping is not None:
        raise ConfigError("a mapping file is for CSV / Parquet logs; a native log is read by its format", path=path)
    if vehicle is None:
        raise ConfigError("a native log needs the vehicle (its motor model and rotor geometry)", path=path)
    from cosim.identify.formats.assemble import assemble

    return assemble(read_streams(path), vehicle, vehicle_path)


def read_log(path: str | Path, mapping: LogMap | str | Path | None = None, vehicle: Vehicle | None = None,
             vehicle_path: str | Path | None = None) -> FlightLog:
    """Read and validate a measured flight log; with ``vehicle``, also check the rotor count against it. A native
    format goes through its reader and :func:`~cosim.identify.formats.assemble.assemble` (``vehicle_path`` names
    the vehicle file in its errors); CSV / Parquet through the mapping file."""
    p = Path(path)
    native = _native(p, mapping, vehicle, vehicle_path)
    if native is not None:
        return native
    map_path = None if mapping is None or isinstance(mapping, LogMap) else Path(mapping)
    if map_path is not None:
        mapping = load_log_map(map_path)
    assert mapping is None or isinstance(mapping, LogMap)
    m = mapping or LogMap()
    df = _read_table(p)
    if len(df) < MIN_SAMPLES:
        raise ConfigError(f"too few rows ({len(df)}; at least {MIN_SAMPLES} are needed)", path=p)

    def col(name: str) -> np.ndarray:
        return _column(df, name, m.columns.get(name, name), p)

    t = col("t") * TIME_UNITS[m.time_unit]
    dt = np.diff(t)
    if not np.all(dt > 0):
        k = int(np.flatnonzero(~(dt > 0))[0]) + 1
        raise ConfigError(f"time must be strictly increasing (row {k}: t = {t[k]:.9g} s after {t[k - 1]:.9g} s)",
                          path=p, field=m.columns.get("t", "t"))
    pos = np.column_stack([col(c) for c in POSITION])
    if m.quaternion is not None:
        raw = np.column_stack([_column(df, f"q[{i}]", src, p) for i, src in enumerate(m.quaternion)])
        quat = raw if m.quaternion_order == "wxyz" else raw[:, [3, 0, 1, 2]]
    else:
        quat = np.column_stack([col(c) for c in QUATERNION])
    norms = np.linalg.norm(quat, axis=1)
    if np.any(norms < 0.5) or np.any(norms > 1.5):
        k = int(np.flatnonzero((norms < 0.5) | (norms > 1.5))[0])
        field_name = m.quaternion[0] if m.quaternion else m.columns.get("qw", "qw")
        raise ConfigError(f"quaternion norm {norms[k]:.3g} at row {k} is not close to 1 (wrong columns or order?)",
                          path=p, field=field_name)
    quat = quat / norms[:, None]
    flips = np.cumsum(np.r_[0, (np.einsum("ij,ij->i", quat[1:], quat[:-1]) < 0).astype(int)]) % 2
    quat = np.where(flips[:, None] == 1, -quat, quat)  # q and -q are one attitude: keep the series continuous
    has_v = all(m.columns.get(c, c) in df.columns for c in VELOCITY)
    vel = np.column_stack([col(c) for c in VELOCITY]) if has_v else None
    rates = np.column_stack([col(c) for c in RATES])
    extras = {c: col(c) for c in EXTRAS if m.columns.get(c, c) in df.columns}
    forces = _forces(df, m, p, mapping_given=mapping is not None)
    n = forces.shape[1]
    if vehicle is not None and n != vehicle.n_rotors:
        if m.thrust is not None:
            raise ConfigError(f"{n} PWM column(s) but vehicle {vehicle.name!r} has {vehicle.n_rotors} rotors",
                              path=map_path or p, field="thrust.pwm")
        field_name = f"f{n}" if n > vehicle.n_rotors else f"f{vehicle.n_rotors}"
        raise ConfigError(f"the log has {n} rotor force column(s) but vehicle {vehicle.name!r} has "
                          f"{vehicle.n_rotors} rotors", path=p, field=field_name)
    return FlightLog(p, t, pos, quat, vel, rates, forces, extras)


def crop(flight: FlightLog, start: float | None = None, end: float | None = None) -> FlightLog:
    """The samples with ``start <= t <= end`` (``--from`` / ``--to``, seconds on the log's clock; None: that end
    of the log), before anything else reads the log: a part of a flight in which something changed is identified
    on its own. A range outside the log, empty, or with fewer than :data:`MIN_SAMPLES` samples: ConfigError naming
    the option."""
    if start is None and end is None:
        return flight
    first, last = float(flight.t[0]), float(flight.t[-1])
    span = f"the log runs {first:.2f}-{last:.2f} s"
    if start is not None and end is not None and not end > start:
        raise ConfigError(f"empty time range: --to {end:g} s is not after --from {start:g} s", path=flight.path,
                          field="--to")
    if start is not None and start > last:
        raise ConfigError(f"{start:g} s is after the end of the log ({span})", path=flight.path, field="--from")
    if end is not None and end < first:
        raise ConfigError(f"{end:g} s is before the start of the log ({span})", path=flight.path, field="--to")
    keep = (flight.t >= (first if start is None else start)) & (flight.t <= (last if end is None else end))
    if keep.sum() < MIN_SAMPLES:
        option = "--from" if start is not None else "--to"
        raise ConfigError(f"{int(keep.sum())} samples in the time range (at least {MIN_SAMPLES} are needed; {span})",
                          path=flight.path, field=option)
    return dataclasses.replace(flight, t=flight.t[keep], p=flight.p[keep], q=flight.q[keep],
                               v=None if flight.v is None else flight.v[keep], w=flight.w[keep], f=flight.f[keep],
                               extras={k: v[keep] for k, v in flight.extras.items()})


def _forces(df: _Table, m: LogMap, path: Path, mapping_given: bool) -> np.ndarray:
    if m.thrust is not None:
        pwm = np.column_stack([_column(df, f"pwm[{i}]", c, path) for i, c in enumerate(m.thrust.pwm)])
        volt = _column(df, "voltage", m.thrust.voltage, path) if m.thrust.voltage else None
        return m.thrust.forces(pwm, volt)
    try:
        sources = _rotor_columns(df, m)
    except KeyError as missing:
        raise ConfigError("missing column (rotor force columns must be f1..fn without gaps)", path=path,
                          field=str(missing.args[0])) from None
    if not sources:
        hint = " (or give a [thrust] map)" if mapping_given else " (a foreign log needs a mapping file: --map)"
        raise ConfigError(f"missing column: no commanded rotor forces f1..fn{hint}", path=path, field="f1")
    return np.column_stack([_column(df, f"f{i + 1}", s, path) for i, s in enumerate(sources)])
