"""``cosim`` command line. Bad input exits with code 2 and one line naming the file and field, no traceback.

Every command's module is imported only when that command runs (or ``--help`` lists it): the table
:data:`COMMANDS` names them, :class:`LazyGroup` loads one on demand. ``cosim identify`` so pays for the libraries
it uses, not for zenoh, torch or the analysis stack the other commands load (≤ 5 s cold).
"""

from __future__ import annotations

import importlib
import os
import sys
from typing import Any

import typer
from typer import _click as click  # Typer 0.29 vendors click: its group's types are these
from typer.core import TyperGroup
from typer.main import get_command_from_info, get_group
from typer.models import CommandInfo

#: Command name -> ``module:attribute`` (a command function, or a Typer app for a group), in ``--help`` order.
COMMANDS = {
    "build-fmu": "cosim.cli.plant:build_fmu_cmd",
    "hover": "cosim.cli.plant:hover",
    "run": "cosim.cli.run:run",
    "status": "cosim.cli.control:status",
    "swap": "cosim.cli.control:swap",
    "stop": "cosim.cli.control:stop",
    "train-gp": "cosim.gp.commands:train_gp_cmd",
    "identify": "cosim.closure.commands:identify_cmd",
    "report": "cosim.analysis.commands:report_cmd",
    "compare": "cosim.analysis.commands:compare_cmd",
    "export": "cosim.viewing.commands:export_cmd",
    "sweep": "cosim.sweep.commands:sweep_cmd",
    "bench": "cosim.timing.commands:bench_app",  # cosim bench compare | history | set-baseline
}


#: Commands that hold nothing at exit once their output is flushed (every file written and closed): the process
#: ends with ``os._exit``, skipping the interpreter's teardown of ~1000 modules (0.3-0.5 s on the busy machine).
QUICK_EXIT = frozenset({"identify"})
_invoked: list[str] = []


class LazyGroup(TyperGroup):
    """The ``cosim`` group: lists every name of :data:`COMMANDS`, imports a command's module when it is used."""

    def resolve_command(self, ctx: click.Context, args: list[str]) -> tuple[str | None, click.Command | None,
                                                                          list[str]]:
        name, command, rest = super().resolve_command(ctx, args)
        if name is not None:
            _invoked.append(name)
        return name, command, rest

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [*COMMANDS, *(name for name in self.commands if name not in COMMANDS)]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in self.commands and cmd_name in COMMANDS:
            self.commands[cmd_name] = _load(cmd_name, self.rich_markup_mode)
        return self.commands.get(cmd_name)


def _load(name: str, markup: typer.core.MarkupMode) -> click.Command:
    """The click command of ``COMMANDS[name]``, built as Typer builds a registered one."""
    module, attribute = COMMANDS[name].split(":")
    target = getattr(importlib.import_module(module), attribute)
    if isinstance(target, typer.Typer):
        group = get_group(target)
        group.name = name
        return group
    return get_command_from_info(CommandInfo(name=name, callback=target),
                                 pretty_exceptions_short=app.pretty_exceptions_short, rich_markup_mode=markup)


class _Cosim(typer.Typer):
    """The ``cosim`` entry point (``cosim.cli:app``): Typer's, ending a :data:`QUICK_EXIT` command at once."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        try:
            return super().__call__(*args, **kwargs)
        except SystemExit as done:
            code = done.code or 0
            if not (isinstance(code, int) and _invoked and _invoked[-1] in QUICK_EXIT):
                raise
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


app = _Cosim(cls=LazyGroup, no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  help="Software-in-the-loop co-simulation of multirotors in confined spaces.")


@app.callback()
def _group() -> None:
    """(A callback makes ``app`` a group while its commands are only named in :data:`COMMANDS`.)"""


def main() -> None:
    app()
