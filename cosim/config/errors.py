"""One error type for every bad config input, with messages a user can act on.

Users edit TOML by hand; a stack trace through pydantic tells them nothing. Every failure is turned into
``<file>: <field path>: <what is wrong>`` so that the CLI can print one line and exit.
"""

from __future__ import annotations

import contextlib
import difflib
import functools
import sys
import types
import typing
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, ParamSpec, TypeVar

from pydantic import BaseModel, ValidationError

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


def _members(tp: Any) -> list[Any]:
    """The alternatives of a type: Annotated unwrapped, Optional / Union split."""
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [m for a in typing.get_args(tp) for m in _members(a)]
    return [tp]


def _model_keys(model: type[BaseModel]) -> dict[str, Any]:
    """Key → annotation of a model's fields, under their names and their aliases."""
    keys: dict[str, Any] = {}
    for name, info in model.model_fields.items():
        keys[name] = info.annotation
        if info.alias:
            keys[info.alias] = info.annotation
    return keys


def _descend(tps: list[Any], part: str | int) -> list[Any]:
    """The types at ``part`` below any of ``tps`` (a field, a list item, a dict value or a union tag)."""
    out: list[Any] = []
    for tp in (m for t in tps for m in _members(t)):
        args = typing.get_args(tp)
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            keys = _model_keys(tp)
            if isinstance(part, str) and part in keys:
                out.append(keys[part])
            elif isinstance(part, str) and any(part in typing.get_args(a) for a in map(_literal, keys.values())):
                out.append(tp)  # pydantic puts a tagged union's tag in the loc: stay on the member it picked
        elif isinstance(part, int) and typing.get_origin(tp) in (list, tuple, Sequence) and args:
            out.append(args[0])
        elif isinstance(part, str) and typing.get_origin(tp) is dict and len(args) == 2:
            out.append(args[1])
    return out


def _literal(tp: Any) -> Any:
    lits = [m for m in _members(tp) if typing.get_origin(m) is typing.Literal]
    return lits[0] if lits else None


def valid_keys(model: type[BaseModel], section: Sequence[str | int]) -> list[str]:
    """The keys a config file may use at ``section`` (a pydantic loc), for "did you mean" suggestions."""
    tps: list[Any] = [model]
    for part in section:
        tps = _descend(tps, part)
    names: list[str] = []
    for tp in (m for t in tps for m in _members(t)):
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            names += [k for k in _model_keys(tp) if k not in names]
    return names


def unknown_key_message(key: str, section: str | None, valid: Sequence[str]) -> str:
    """``unknown key `duraton` in [timing]; did you mean `duration`?`` (or the valid keys when nothing is close)."""
    where = f"[{section}]" if section else "the top level"
    close = difflib.get_close_matches(key, list(valid), n=1, cutoff=0.6)
    if close:
        return f"unknown key `{key}` in {where}; did you mean `{close[0]}`?"
    if valid:
        return f"unknown key `{key}` in {where} (valid keys: {', '.join(sorted(valid))})"
    return f"unknown key `{key}` in {where}"


def _describe(err: Any, model: type[BaseModel] | None = None) -> tuple[str | None, str]:
    """Field path and message of one pydantic error dict."""
    loc: tuple[str | int, ...] = tuple(err.get("loc", ()))
    if err.get("type") == "extra_forbidden" and loc and isinstance(loc[-1], str):
        valid = valid_keys(model, loc[:-1]) if model is not None else []
        return format_loc(loc), unknown_key_message(loc[-1], format_loc(loc[:-1]), valid)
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


def first_errors(exc: ValidationError) -> list[Any]:
    """pydantic's errors with unknown keys first: a mistyped key also reads as a missing one, and the typo is
    what the user must fix."""
    return sorted(exc.errors(), key=lambda e: e.get("type") != "extra_forbidden")


def format_validation_error(path: str | Path | None, exc: ValidationError,
                            model: type[BaseModel] | None = None) -> ConfigError:
    """Condense a pydantic ValidationError into one ConfigError: the first error, plus how many others.
    With the validated ``model``, an unknown key names the closest valid one."""
    errors = first_errors(exc)
    if not errors:  # pragma: no cover - pydantic never raises an empty ValidationError
        return ConfigError(str(exc), path=path)
    field, message = _describe(errors[0], model)
    parent = tuple(errors[0].get("loc", ()))[:-1]
    explained = [e for e in errors[1:] if e.get("type") == "missing" and tuple(e.get("loc", ()))[:-1] == parent
                 and f"did you mean `{e['loc'][-1]}`?" in message]  # the key the typo was meant to be
    others = len(errors) - 1 - len(explained)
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
