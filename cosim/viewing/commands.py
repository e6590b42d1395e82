"""``cosim export RUN --mcap``: a finished (or hard-killed) run directory as one MCAP file for Foxglove."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cosim.config.errors import ConfigError
from cosim.console import console, fail


def export_cmd(
    run: Annotated[Path, typer.Argument(help="run directory (runs/<run_id>/), or a run id under --runs-dir")],
    mcap: Annotated[bool, typer.Option(help="write RUN/run.mcap (Foxglove, Lichtblick; docs/viewing.md)")] = False,
    out: Annotated[Path | None, typer.Option(help="where the MCAP goes (default RUN/run.mcap)")] = None,
    runs_dir: Annotated[Path, typer.Option(help="where a run id is looked up")] = Path("runs"),
) -> None:
    """Export a run for viewers: the 3D scene, poses, errors, rotor forces, solve times, events, every tick."""
    from cosim.viewing.export import export_mcap

    if not mcap:
        raise fail("export: name a format (--mcap)")
    run_dir = run if run.is_dir() or len(run.parts) > 1 else runs_dir / run
    try:
        path = export_mcap(run_dir, out)
    except ConfigError as exc:
        raise fail(str(exc)) from None
    except OSError as exc:
        raise fail(f"{out or run_dir}: cannot write the MCAP ({exc.strerror or exc})") from None
    console.print(f"mcap: {path} (open it in Foxglove or Lichtblick; docs/viewing.md)", highlight=False,
                  soft_wrap=True)
