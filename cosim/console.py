"""The command line's consoles, its progress displays and its one way to fail: ``error: <message>`` on stderr,
an exit code, no traceback. Every ``cosim`` sub-command uses these, so bad input looks the same everywhere.

Not a terminal (CI logs, a pipe): rich would cut tables to 80 columns; these consoles are 200 wide there
(``COLUMNS`` still wins), and the progress displays draw nothing at all (:func:`progress_bar`; rich alone would
still print a non-transient bar's last frame). ``FORCE_COLOR=1`` makes rich treat a pipe as a terminal.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn, TimeElapsedColumn

PIPE_WIDTH = 200  # columns when not a terminal: the widest summary table fits

#: ``stage(name)``: the stage called ``name`` begins (see :func:`stage_progress`).
StageHook = Callable[[str], None]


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


def progress_bar(*columns: str | ProgressColumn, transient: bool = True, refresh_per_second: float = 10,
                 target: Console | None = None) -> Progress:
    """A rich Progress on the shared console that draws on a terminal only. ``transient``: erased when done
    (else its last frame stays, on a terminal). Lines printed on the console meanwhile appear above it."""
    shown = target or console
    return Progress(*columns, console=shown, transient=transient, refresh_per_second=refresh_per_second,
                    disable=not shown.is_terminal)


@contextmanager
def stage_progress(title: str, stages: Sequence[str], target: Console | None = None) -> Iterator[StageHook]:
    """A bar over a command's named ``stages`` (done/total, the current one, time so far); the hook it yields
    is called with each stage's name as that stage begins (a name not in ``stages`` is shown, not counted)."""
    names = list(stages)
    with progress_bar(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                      TextColumn("{task.fields[stage]}"), TimeElapsedColumn(), target=target) as bar:
        task = bar.add_task(title, total=len(names), stage="")

        def begin(name: str) -> None:
            done = names.index(name) if name in names else bar.tasks[0].completed
            bar.update(task, completed=done, stage=f"{name}…")

        yield begin
        bar.update(task, completed=len(names), stage="done")
