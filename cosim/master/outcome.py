"""How a run ended: the manifest's ``status`` and the exit code of ``cosim run`` that follows it (one table).

A run ends exactly once; the first ending recorded wins (a divergence after a stop request stays "stopped").
"""

from __future__ import annotations

#: status -> (exit code, meaning). README.md carries the same table.
OUTCOMES: dict[str, tuple[int, str]] = {
    "completed": (0, "flew the scenario's full duration (or to its own stop event)"),
    "stopped": (0, "an operator's stop request (cosim stop / a stop_run control message)"),
    "invalid_input": (2, "a bad scenario, option or file; nothing started"),
    "diverged": (3, "the vehicle left safety.max_position_error of its reference"),
    "controller_failed": (4, "a controller failed (raised, went silent, sent invalid commands) with no standby"),
    "io_error": (5, "the run directory could not be written (disk full, read-only); what was written is kept"),
    "plant_failed": (6, "the plant FMU returned an error"),
    "interrupted": (130, "SIGINT / SIGTERM to the master"),
}
#: Statuses while a run is not over yet (written into the manifest as the run goes).
RUNNING = ("starting", "running")


def exit_code(status: str) -> int:
    """The process exit code for a final status (1 for anything not in the table)."""
    return OUTCOMES.get(status, (1, ""))[0]
