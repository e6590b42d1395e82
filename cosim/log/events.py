"""The run log's event vocabulary (``events.jsonl``'s ``event`` field): every kind a run writes, declared once.

Each kind says how a time axis marks it: the story's label and the report's colour, or ``None`` for kinds that are
counted rather than drawn (per-tick overruns have their own trace; start and end frame the run). The master writes
only :class:`EventKind` members, and the story, the report and viewers read the marks from :data:`MARKS`, so a new
kind cannot be logged without saying how it is shown (tests/test_event_vocabulary.py checks both).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class EventKind(StrEnum):
    """The ``event`` names of ``events.jsonl``."""

    START = "start"
    END = "end"
    STOP = "stop"
    INTERRUPTED = "interrupted"
    ERROR = "error"
    IO_ERROR = "io_error"
    SET_EFFECT = "set_effect"
    SET_REFERENCE = "set_reference"
    HOLD_INPUTS = "hold_inputs"
    SWAP = "swap"
    SWAP_REJECTED = "swap_rejected"
    NO_CONTROLLER = "no_controller"
    CONTROLLER_JOINED = "controller_joined"
    CONTROLLER_LOST = "controller_lost"
    CONTROLLER_RECOVERED = "controller_recovered"
    CONTROLLER_UNRESPONSIVE = "controller_unresponsive"
    DIVERGED = "diverged"
    OVERRUN = "overrun"
    MASTER_LAG = "master_lag"
    LATE_COMMAND = "late_command"
    INVALID_COMMAND = "invalid_command"


@dataclass(frozen=True)
class Mark:
    """How a time axis shows one event: the story's short label and the report's line colour."""

    label: str
    color: str


#: A swap whose ``source`` is ``"failover"`` is marked as a failover, not as a swap.
FAILOVER = Mark("failover", "#ca0020")

#: Every kind's mark; ``None``: counted in the tables, not drawn as a line (a long run has thousands of them, or
#: they frame the run rather than happen in it).
MARKS: dict[EventKind, Mark | None] = {
    EventKind.START: None,
    EventKind.END: None,
    EventKind.STOP: None,
    EventKind.INTERRUPTED: None,
    EventKind.ERROR: None,
    EventKind.IO_ERROR: None,
    EventKind.SET_EFFECT: Mark("effect", "#7b3294"),
    EventKind.SET_REFERENCE: Mark("reference", "#008837"),
    EventKind.HOLD_INPUTS: None,
    EventKind.SWAP: Mark("swap", "#0571b0"),
    EventKind.SWAP_REJECTED: None,
    EventKind.NO_CONTROLLER: None,
    EventKind.CONTROLLER_JOINED: None,
    EventKind.CONTROLLER_LOST: Mark("lost", "#ca0020"),
    EventKind.CONTROLLER_RECOVERED: None,
    EventKind.CONTROLLER_UNRESPONSIVE: Mark("unresponsive", "#ca0020"),
    EventKind.DIVERGED: Mark("diverged", "#000000"),
    EventKind.OVERRUN: None,
    EventKind.MASTER_LAG: None,
    EventKind.LATE_COMMAND: None,
    EventKind.INVALID_COMMAND: None,
}


def mark_of(event: dict[str, object]) -> Mark | None:
    """The mark of one logged event (a dict of events.jsonl), or None for an unmarked or unknown kind."""
    name = event.get("event")
    if name == EventKind.SWAP and event.get("source") == "failover":
        return FAILOVER
    try:
        return MARKS[EventKind(str(name))]
    except ValueError:
        return None
