"""Zenoh key expressions of one run (DESIGN.md §1): everything lives under ``cosim/<run_id>/``.

A per-run namespace lets several runs share one machine without cross-talk; the names are validated here so
that a run id or controller name can never smuggle a ``/`` or a wildcard into a key expression.
"""

from __future__ import annotations

import re

#: Run ids and controller names: what is safe inside one key-expression chunk (no ``/``, ``*``, ``$``, ``?``, ``#``).
NAME_PATTERN = re.compile(r"[A-Za-z0-9_.-]{1,64}")
#: The name under which the master declares its liveliness token; controllers must not take it.
MASTER = "master"
PREFIX = "cosim"


def check_name(value: str, what: str = "name") -> str:
    """Return ``value`` if it is a valid run id / controller name, else raise ValueError saying why."""
    if not isinstance(value, str) or NAME_PATTERN.fullmatch(value) is None:
        raise ValueError(f"invalid {what} {value!r}: must match [A-Za-z0-9_.-]{{1,64}}")
    return value


def _base(run: str) -> str:
    return f"{PREFIX}/{check_name(run, 'run id')}"


def state_key(run: str) -> str:
    """Master -> every controller: the measured state and reference of one tick."""
    return f"{_base(run)}/state"


def cmd_key(run: str, name: str) -> str:
    """Controller ``name`` -> master: its proposed rotor forces for one tick."""
    return f"{_base(run)}/cmd/{check_name(name, 'controller name')}"


def cmd_wildcard(run: str) -> str:
    """Every controller's command key of the run (what the master subscribes to)."""
    return f"{_base(run)}/cmd/*"


def control_key(run: str) -> str:
    """Master -> controllers: rare control messages (swap, stop, status)."""
    return f"{_base(run)}/control"


def alive_key(run: str, name: str) -> str:
    """Liveliness token of a participant (a controller, or :data:`MASTER`)."""
    return f"{_base(run)}/alive/{check_name(name, 'controller name')}"


def alive_wildcard(run: str) -> str:
    """Every liveliness token of the run."""
    return f"{_base(run)}/alive/*"


def status_key(run: str) -> str:
    """The master's own status (a queryable answering JSON: tick, active controller, overruns ...)."""
    return f"{_base(run)}/status"


def controller_status_key(run: str, name: str) -> str:
    """Where controller ``name`` answers a ``status`` control message (a ControlMsg with its counters)."""
    return f"{_base(run)}/status/{check_name(name, 'controller name')}"


def controller_status_wildcard(run: str) -> str:
    return f"{_base(run)}/status/*"


def last_chunk(key: str) -> str:
    """The final chunk of a key, e.g. the controller name of ``cosim/r1/cmd/pid`` or ``cosim/r1/alive/pid``."""
    return str(key).rsplit("/", 1)[-1]
