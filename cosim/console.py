"""The command line's consoles and its one way to fail: ``error: <message>`` on stderr, an exit code, no
traceback. Every ``cosim`` sub-command uses these, so bad input looks the same everywhere.

Not a terminal (CI logs, a pipe): rich would cut tables to 80 columns; these consoles are 200 wide there
(``COLUMNS`` still wins), and rich's live displays (progress bars, spinners) draw nothing.
"""

from __future__ import annotations

import os

import typer
from rich.console import Console
from rich.markup import escape

PIPE_WIDTH = 200  # columns when not a terminal: the widest summary table fits


def _console(stderr: bool = False) -> Console:
    probe = Console(stderr=stderr)
    if probe.is_terminal or "COLUMNS" in os.environ:
        return probe
    return Console(stderr=stderr, width=PIPE_WIDTH)


console = _console()
err_console = _console(stderr=True)


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print the error (escaped: field paths like ``rotors[2]`` are not rich markup) and return the exit."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    return typer.Exit(code)
