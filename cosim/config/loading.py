"""Read a TOML file into a validated model, and the field types every config model shares.

The loader is the single place where files are opened, so it is the single place that guarantees "bad input
only ever raises ConfigError" — however the file is bad (missing, a directory, not UTF-8, not TOML, wrong).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, TypeVar

from pydantic import BaseModel, BeforeValidator, Field, Strict, ValidationError

from cosim.config.errors import ConfigError, format_validation_error

T = TypeVar("T", bound=BaseModel)

#: A float that must be finite; strict so that TOML strings ("2.4") and booleans are rejected, not coerced.
#: Integers are accepted (``mass = 2`` is fine).
FiniteFloat = Annotated[float, Strict(), Field(allow_inf_nan=False)]


def fixed_length(n: int) -> BeforeValidator:
    """A pre-check that a list has exactly ``n`` entries, so the error says so instead of "[2]: Field required"."""

    def check(v: Any) -> Any:
        if isinstance(v, (list, tuple)) and len(v) != n:
            raise ValueError(f"must have {n} numbers (got {len(v)})")
        return v

    return BeforeValidator(check)


#: A 3-vector of finite floats, e.g. a position or an axis.
Vec3 = Annotated[tuple[FiniteFloat, FiniteFloat, FiniteFloat], fixed_length(3)]
#: A (first, second) pair of finite floats, e.g. limits or an interval.
Pair = Annotated[tuple[FiniteFloat, FiniteFloat], fixed_length(2)]
#: Tolerance of every "must be a unit vector" check: tight enough that nothing is silently renormalised.
UNIT_TOL = 1e-6


def repo_root() -> Path:
    """The repository root (the directory holding the ``cosim`` package), where ``scenarios/`` lives."""
    return Path(__file__).resolve().parents[2]


def check_unit(v: Sequence[float], what: str) -> None:
    """Raise ValueError unless ``v`` has norm within UNIT_TOL of 1: a typo'd axis must not be renormalised."""
    norm = math.sqrt(sum(c * c for c in v))
    if not abs(norm - 1.0) <= UNIT_TOL:
        raise ValueError(f"{what} must be a unit vector (norm {norm:.9g})")


def load_toml(path: str | Path, model: type[T]) -> T:
    """Parse ``path`` as TOML and validate it as ``model``; any problem raises ConfigError naming the file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError("file not found", path=p) from None
    except IsADirectoryError:
        raise ConfigError("is a directory, not a file", path=p) from None
    except OSError as err:
        raise ConfigError(f"cannot read file ({err.strerror or err})", path=p) from None
    except ValueError as err:  # e.g. an embedded NUL byte in the path
        raise ConfigError(f"invalid path ({err})", path=p) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        line = raw[: err.start].count(b"\n") + 1
        raise ConfigError(f"not valid UTF-8 text (line {line})", path=p) from None
    try:
        data: dict[str, Any] = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        # The message already names the place, e.g. "Expected '=' after a key ... (at line 3, column 7)".
        message = str(err)
        if "at end of document" in message:  # name the line here too: the last one
            message += f" (line {len(text.splitlines())})"
        raise ConfigError(f"TOML syntax error: {message}", path=p) from None
    except RecursionError:
        raise ConfigError("TOML nested too deeply", path=p) from None
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise format_validation_error(p, err, model) from None
