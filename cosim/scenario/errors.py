"""One :class:`~cosim.config.errors.ConfigError` from a scenario's pydantic errors, with the field path the
user wrote: the tagged unions' tags (``kind``, ``action``) out of the path, and tag errors at the tag."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ValidationError

from cosim.config.errors import (
    ConfigError,
    LocatedValueError,
    first_errors,
    format_loc,
    format_validation_error,
    unknown_key_message,
    valid_keys,
)
from cosim.scenario.events import EVENT_ACTIONS
from cosim.scenario.reference_specs import REFERENCE_KINDS

__all__ = ["condense"]


def _strip_tags(loc: tuple[str | int, ...]) -> tuple[str | int, ...]:
    """Drop the discriminator tags pydantic puts into the locations of tagged-union members.

    ``("reference", "circle", "radius")`` → ``("reference", "radius")``, and likewise for ``events[i]`` and the
    reference of a ``set_reference`` event; only these exact positions are touched.
    """
    out = list(loc)
    if len(out) >= 2 and out[0] == "reference" and out[1] in REFERENCE_KINDS:
        del out[1]
    if len(out) >= 3 and out[0] == "events" and isinstance(out[1], int) and out[2] in EVENT_ACTIONS:
        del out[2]
        if len(out) >= 4 and out[2] == "reference" and out[3] in REFERENCE_KINDS:
            del out[3]
    return tuple(out)


def condense(path: Path | None, err: ValidationError, model: type[BaseModel]) -> ConfigError:
    """Like :func:`format_validation_error`, with union tags out of the field path and tag errors at the tag."""
    condensed = format_validation_error(path, err, model)
    first = first_errors(err)[0]
    loc = tuple(first.get("loc", ()))
    raw_loc = loc
    cause = (first.get("ctx") or {}).get("error")
    if isinstance(cause, LocatedValueError):
        loc += cause.loc
    loc = _strip_tags(loc)
    message = condensed.message
    kind = first.get("type")
    if kind == "extra_forbidden" and loc:
        others = message[message.index(" (and "):] if " (and " in message else ""
        message = unknown_key_message(str(loc[-1]), format_loc(loc[:-1]), valid_keys(model, raw_loc[:-1])) + others
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        tag, choices = ("kind", REFERENCE_KINDS) if loc[-1:] == ("reference",) else ("action", EVENT_ACTIONS)
        loc += (tag,)
        others = message[message.index(" (and "):] if " (and " in message else ""
        got = (first.get("ctx") or {}).get("tag")
        what = f"unknown {tag} {got!r}" if kind == "union_tag_invalid" else f"missing {tag}"
        message = f"{what} (choose from: {', '.join(choices)})" + others
    return ConfigError(message, path=path, field=format_loc(loc))
