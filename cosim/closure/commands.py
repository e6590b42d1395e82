"""``cosim identify LOG --vehicle V.toml --env E.toml [--map M.toml] [--json] [--out DIR] [--closed-loop S]
[--from T0] [--to T1]``.

:func:`run_closure` runs the stages one way: identification (:func:`cosim.identify.commands.identify_log`),
with a scenario the closed loop (:mod:`cosim.closure.closed_loop`), then result.json and the report, once, with
everything in (:func:`cosim.identify.commands.write_outcome`); :func:`identify_cmd` is its command line. Bad input
prints one line ``error: <file>: <column/field>: <what>`` and exits with code 2.
"""

from __future__ import annotations

import json
import sys
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import Annotated, Any

import typer

from cosim.config.errors import ConfigError, config_errors_exit
from cosim.console import StageHook, stage_progress
from cosim.identify.commands import Outcome, identify_log, identify_stages, print_summary, write_outcome

CLOSED_LOOP = "closed loop (declared, identified, true model)"


def run_closure(log: str | Path, vehicle_file: str | Path, environment_file: str | Path,
                map_file: str | Path | None = None, out_dir: str | Path | None = None, *,
                closed_loop: str | Path | None = None, report: bool = True, stage: StageHook | None = None,
                **options: Any) -> Outcome:
    """:func:`identify_log` (``options`` are its keywords), the closed loop on ``closed_loop``, then
    :func:`write_outcome`; ``stage(name)`` as each of :func:`closure_stages` begins."""
    import time

    from cosim.closure.closed_loop import fly_closed_loop
    from cosim.config.environment import load_environment
    from cosim.config.vehicle import load_vehicle

    begin = stage or (lambda _name: None)
    outcome = identify_log(log, vehicle_file, environment_file, map_file, out_dir, stage=stage, **options)
    if closed_loop is not None:
        begin(CLOSED_LOOP)
        start = time.perf_counter()
        ident = outcome.identification
        outcome.closed_loop = fly_closed_loop(Path(closed_loop), load_vehicle(vehicle_file),
                                              load_environment(environment_file), outcome.files["model"],
                                              outcome.out_dir, {"before": ident.rmse_before, "after": ident.rmse_after})
        outcome.seconds["closed_loop"] = time.perf_counter() - start
    write_outcome(outcome, report=report, stage=stage)
    return outcome


def closure_stages(gp: bool, closed_loop: bool, report: bool = True) -> list[str]:
    """The stage names :func:`run_closure` reports, in order: identification's, the closed loop, the report."""
    return [*identify_stages(gp, report=False), *([CLOSED_LOOP] if closed_loop else []), *(["report"] * report)]


def identify_cmd(
    log: Annotated[Path, typer.Argument(help="measured flight log: CSV, Parquet or a run directory")],
    vehicle: Annotated[Path, typer.Option("--vehicle", help="declared vehicle file (TOML)")],
    env: Annotated[Path, typer.Option("--env", help="declared environment file (TOML)")],
    map_file: Annotated[Path | None, typer.Option("--map", help="mapping file for a foreign log (TOML)")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="print the identification result as JSON only")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="output directory (model, report, GP)")] = None,
    min_explained: Annotated[float | None, typer.Option(
        min=0.0, max=1.0, help="held-out share a term must explain (default: the library's, as --json shows)",
    )] = None,
    window: Annotated[float, typer.Option(min=0.01, max=5.0, help="differentiation window, s")] = 0.2,
    gp: Annotated[bool, typer.Option("--gp/--no-gp", help="fit the residual GP")] = True,
    closed_loop: Annotated[Path | None, typer.Option(
        "--closed-loop", help="scenario (its plant carrying the effect) flown under the NMPC with the declared, "
        "the identified and the true model")] = None,
    t_from: Annotated[float | None, typer.Option(
        "--from", help="identify the log from this time on (s, the log's clock; cropped before anything else)")] = None,
    t_to: Annotated[float | None, typer.Option("--to", help="identify the log up to this time (s)")] = None,
) -> None:
    """Find the residual, trace it to effects the declared model lacks, add them, report before/after."""
    from cosim.identify.residual import ResidualOptions
    from cosim.identify.select import SelectOptions

    bar: AbstractContextManager[StageHook | None] = (  # --json: stdout is the JSON and nothing else
        nullcontext() if json_out else stage_progress("identify", closure_stages(gp, closed_loop is not None)))
    with config_errors_exit(), bar as stage:
        try:
            outcome = run_closure(
                log, vehicle, env, map_file, out, residual_options=ResidualOptions(window_s=window),
                select_options=SelectOptions() if min_explained is None else SelectOptions(min_explained=min_explained),
                gp=gp, closed_loop=closed_loop, stage=stage, time_range=(t_from, t_to))
        except ValueError as exc:  # e.g. an unusable combination of options
            raise ConfigError(str(exc), path=log) from None
    if json_out:
        sys.stdout.write(json.dumps(outcome.document) + "\n")
    else:
        print_summary(outcome)


def main() -> None:  # pragma: no cover - `python -m cosim.closure.commands`
    typer.run(identify_cmd)


if __name__ == "__main__":  # pragma: no cover
    main()
