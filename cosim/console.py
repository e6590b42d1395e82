"""The command line's consoles and its one way to fail: ``error: <message>`` on stderr, an exit code, no
traceback. Every ``cosim`` sub-command uses these, so bad input looks the same everywhere."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.markup import escape

console = Console()
err_console = Console(stderr=True)


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print the error (escaped: field paths like ``rotors[2]`` are not rich markup) and return the exit."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    return typer.Exit(code)
