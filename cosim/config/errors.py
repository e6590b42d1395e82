"""One error type for every bad config input, with messages a user can act on.

Users edit TOML by hand; a stack trace through pydantic tells them nothing. Every failure is turned into
``<file>: <field path>: <what is wrong>`` so that the CLI can print one line and exit.
"""

from __future__ import annotations

import contextlib
import functools
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, ParamSpec, TypeVar

from pydantic import ValidationError

P = ParamSpec("P")
R = TypeVar("R")

_MAX_INPUT_REPR = 60


class ConfigError(Exception):
    """A config file (or value) is missing, unreadable, malformed or fails validation."""

    def __init__(self, message: str, *, path: str | Path | None = None, field: str | None = None) -> None:
        super().__init__(message)
        self.path: Path | None = Path(path) if path is not None else None
        self.field: str | None = field
        self.message: str = message

    def __str__(self) -> str:
        parts = [str(p) for p in (self.path, self.field) if p is not None]
        return ": ".join([*parts, self.message])

    def __repr__(self) -> str:
        return f"ConfigError({self.message!r}, path={self.path!r}, field={self.field!r})"


class LocatedValueError(ValueError):
    """A ValueError raised by a validator about a sub-field of the value it validates.

    Pydantic locates a validator's error at the validated field only; a cross-field check on, say, ``effects``
    that is really about ``effects[1].surface`` raises this with ``loc=(1, "surface")`` and
    :func:`format_validation_error` appends it to the field path.
    """

    def __init__(self, loc: Sequence[str | int], message: str) -> None:
        super().__init__(message)
        self.loc: tuple[str | int, ...] = tuple(loc)


def format_loc(loc: Sequence[str | int]) -> str | None:
    """Turn a pydantic loc tuple into ``a.b[2].c``; None for the document root."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else part
    return out or None


def _describe(err: Any) -> tuple[str | None, str]:
    """Field path and message of one pydantic error dict."""
    loc: tuple[str | int, ...] = tuple(err.get("loc", ()))
    ctx = err.get("ctx") or {}
    cause = ctx.get("error")
    if err.get("type") in ("value_error", "assertion_error") and isinstance(cause, Exception):
        # Our own validators' messages are already complete; drop pydantic's "Value error, " prefix.
        message = str(cause)
        if isinstance(cause, LocatedValueError):
            loc = loc + cause.loc
    else:
        message = str(err.get("msg", "invalid value"))
        value = err.get("input")
        if err.get("type") != "missing" and isinstance(value, (bool, int, float, str)):
            shown = repr(value)
            if len(shown) > _MAX_INPUT_REPR:
                shown = shown[: _MAX_INPUT_REPR - 3] + "..."
            message += f" (got {shown})"
    return format_loc(loc), message


def format_validation_error(path: str | Path | None, exc: ValidationError) -> ConfigError:
    """Condense a pydantic ValidationError into one ConfigError: the first error, plus how many others."""
    errors = exc.errors()
    if not errors:  # pragma: no cover - pydantic never raises an empty ValidationError
        return ConfigError(str(exc), path=path)
    field, message = _describe(errors[0])
    others = len(errors) - 1
    if others:
        message += f" (and {others} more error{'s' if others > 1 else ''})"
    return ConfigError(message, path=path, field=field)


@contextlib.contextmanager
def config_errors_exit() -> Iterator[None]:
    """Print ``error: <message>`` to stderr and exit with status 2 on ConfigError, without a traceback.

    Usable as ``with config_errors_exit(): ...`` or as a decorator ``@config_errors_exit()``.
    """
    try:
        yield
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


def exit_on_config_error(fn: Callable[P, R]) -> Callable[P, R]:
    """Decorator form of :func:`config_errors_exit` for CLI entry points."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        with config_errors_exit():
            return fn(*args, **kwargs)

    return wrapper
