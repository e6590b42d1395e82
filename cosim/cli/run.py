"""``cosim run SCENARIO``: fly a scenario with a live progress bar, then print its summary, story and report.

Bad options and files exit 2 with one line before anything starts; a run that ends early exits with its
outcome's code (:func:`cosim.master.outcome.exit_code`), Ctrl-C with 130.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, NoReturn

import typer
from rich.table import Table

from cosim.cli.common import tls_entries
from cosim.config.errors import ConfigError
from cosim.console import console, fail, progress_bar

if TYPE_CHECKING:
    from cosim.master.loop import Master, RunError, RunOptions
    from cosim.scenario.schema import Scenario

MODES = ("lockstep", "realtime")
DEFAULT_LIVE = "127.0.0.1:8765"


def run(
    scenario: Annotated[Path, typer.Argument(help="scenario file (TOML)")],
    mode: Annotated[str | None, typer.Option(help="lockstep | realtime (default: the scenario's)")] = None,
    duration: Annotated[float | None, typer.Option(help="override the scenario's duration, s")] = None,
    out: Annotated[Path, typer.Option(help="directory that receives runs/<run_id>/")] = Path("runs"),
    run_id: Annotated[str | None, typer.Option(help="run id (default: time-scenario-random)")] = None,
    listen: Annotated[str | None, typer.Option(help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447")] = None,
    report: Annotated[bool, typer.Option(help="also write RUN/report/ (tables and plots)")] = False,
    tls_config: Annotated[Path | None, typer.Option(help="Zenoh TLS settings (JSON) for a tls/ --listen")] = None,
    rt_priority: Annotated[bool, typer.Option(help="realtime mode: SCHED_FIFO for the master and its controllers "
                                                   "where permitted (see docs/timing.md)")] = True,
    insecure: Annotated[bool, typer.Option(help="allow --listen beyond loopback without TLS (trusted network "
                                                "only; see docs/security.md)")] = False,
    fleet: Annotated[str | None, typer.Option(help="zenoh | inprocess (lockstep, no processes; default: the "
                                                  "scenario's timing.fleet)")] = None,
    mcap: Annotated[bool, typer.Option(help="also write RUN/run.mcap (Foxglove, Lichtblick; docs/viewing.md)")] = False,
    foxglove: Annotated[bool, typer.Option(help="serve the run live to Foxglove on 127.0.0.1:8765 (docs/viewing.md)")
                        ] = False,
    foxglove_at: Annotated[str | None, typer.Option(help="serve the live view on HOST:PORT instead (implies "
                                                         "--foxglove; beyond loopback only with --insecure)")] = None,
) -> None:
    """Fly a scenario: plant FMU + controller processes over Zenoh, deadlines enforced, run log written."""
    from cosim.master.loop import RunOptions
    from cosim.master.outcome import exit_code

    _check_options(mode, fleet, duration, run_id, listen, insecure)
    live_at = _live_address(foxglove_at or (DEFAULT_LIVE if foxglove else None), insecure)
    sc, tls = _load(scenario, tls_config, listen, out, run_id)
    options = RunOptions(mode=mode, duration=duration, runs_dir=out, run_id=run_id, listen=listen, tls=tls,
                         rt_priority=rt_priority, fleet=fleet)
    master, manifest = _fly_live(sc, options, live_at) if live_at else _fly(sc, options)
    _print_outcome(master.run_dir, manifest, report)
    if mcap:
        _write_mcap(master.run_dir)
    if manifest["status"] not in ("completed", "stopped"):
        console.print(f"[bold red]run ended early[/] ({manifest['status']}): {manifest['stop_reason']} "
                      "(recorded up to there)")
        raise typer.Exit(exit_code(manifest["status"]))


def _check_options(mode: str | None, fleet: str | None, duration: float | None, run_id: str | None,
                   listen: str | None, insecure: bool) -> None:
    """The options alone, before any file is read (one line, exit 2)."""
    from cosim.bus.keys import check_name
    from cosim.bus.session import check_endpoint, exposure_error

    if mode is not None and mode not in MODES:
        raise fail(f"--mode: expected one of {', '.join(MODES)}, got {mode!r}")
    if fleet is not None and fleet not in ("zenoh", "inprocess"):
        raise fail(f"--fleet: expected zenoh or inprocess, got {fleet!r}")
    if duration is not None and not (0 < duration <= 86400):
        raise fail(f"--duration: expected 0 < S <= 86400, got {duration}")
    try:
        if run_id is not None:
            check_name(run_id, "--run-id")
        if listen is not None:
            check_endpoint(listen)
            exposed = exposure_error(listen)
            if exposed and not insecure:
                raise ValueError(f"--listen: {exposed}")
    except ValueError as exc:
        raise fail(str(exc)) from None


def _live_address(address: str | None, insecure: bool) -> tuple[str, int] | None:
    from cosim.viewing.live import parse_address

    try:
        return parse_address(address, insecure) if address is not None else None
    except ValueError as exc:
        raise fail(str(exc)) from None


def _fly_live(sc: Scenario, options: RunOptions, address: tuple[str, int]) -> tuple[Master, dict]:
    """:func:`_fly` with the live Foxglove server: started first (a busy port: one line, exit 2, nothing run)."""
    from cosim.viewing.live import LiveServer

    try:
        live = LiveServer(*address)
    except OSError as exc:
        raise fail(str(exc)) from None
    console.print(f"foxglove: ws://{live.host}:{live.port} (open it in Foxglove or Lichtblick; docs/viewing.md)",
                  highlight=False, soft_wrap=True)
    options.observers = (live.observer,)
    try:
        return _fly(sc, options)
    finally:
        live.close()


def _write_mcap(run_dir: Path) -> None:
    from cosim.viewing.export import export_mcap

    try:
        with console.status("writing the MCAP recording…"):
            path = export_mcap(run_dir)
    except (ConfigError, OSError) as exc:
        raise fail(f"mcap: {exc}") from None
    console.print(f"mcap: {path} (open it in Foxglove or Lichtblick; docs/viewing.md)", highlight=False,
                  soft_wrap=True)


def _load(scenario: Path, tls_config: Path | None, listen: str | None, out: Path,
          run_id: str | None) -> tuple[Scenario, dict | None]:
    """The scenario, the TLS settings and the preflight checks (controllers, params, model files, --out)."""
    from cosim.master.preflight import preflight
    from cosim.scenario.loading import load_scenario

    try:
        sc = load_scenario(scenario)
        tls = tls_entries(tls_config)
        if listen is not None and listen.startswith("tls/") and tls is None:
            raise ConfigError("a tls/ endpoint needs --tls-config FILE (see docs/remote.md)", field="--listen")
        preflight(sc, scenario, out, run_id)  # before anything starts
    except ConfigError as exc:
        raise fail(str(exc)) from None
    return sc, tls


def _fly(sc: Scenario, options: RunOptions) -> tuple[Master, dict]:
    """Start the master and fly, a progress bar on a terminal (time, active controller, overruns)."""
    from rich.progress import BarColumn, TextColumn, TimeRemainingColumn

    from cosim.master.loop import Master, RunError
    from cosim.master.outcome import exit_code

    # Redrawing holds the GIL: in realtime, 2 Hz (rich's default 10 Hz put a miss every 100 ms on a 2-core machine).
    realtime = (options.mode or sc.timing.mode) == "realtime"
    progress = progress_bar(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                            TimeRemainingColumn(), refresh_per_second=2 if realtime else 10)
    with progress:
        task = progress.add_task(f"{sc.name}", total=1.0, info="starting controllers…")

        def on_progress(done: int, total: int, status: dict) -> None:
            progress.update(task, completed=done / total,
                            info=f"t={status['t']:.1f} s active={status['active']} overruns={status['overruns']}")

        options.progress = on_progress
        try:
            master = Master(sc, options)
        except RunError as exc:
            raise fail(str(exc), exit_code(exc.status)) from None
        console.print(f"run [bold]{master.run_id}[/] → {master.run_dir}/", highlight=False, soft_wrap=True)
        try:
            return master, master.run()
        except RunError as exc:
            ended = exc
    _end_early(ended)  # after the progress display closed


def _end_early(exc: RunError) -> NoReturn:
    """One line and the outcome's exit code. After an I/O fault the run log is closed and the children are
    stopped: the process ends at once (stdio flushed, then ``os._exit``), skipping the interpreter's teardown of
    ~950 modules (1-1.5 s on a busy machine), so it is gone within a second of the failed write."""
    from cosim.master.outcome import exit_code

    failure = fail(str(exc), exit_code(exc.status))
    if exc.status == "io_error":
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(failure.exit_code)
    raise failure


def _print_outcome(run_dir: Path, manifest: dict, report: bool) -> None:
    """Summary tables, the story, Ctrl-C's exit 130, then ``--report``."""
    from cosim.master.summary import tracking_error

    _print_run_summary(run_dir, manifest, tracking_error(run_dir) if manifest["ticks"] else {})
    if manifest["ticks"]:
        _print_story(run_dir)
    if manifest["status"] == "interrupted":
        raise typer.Exit(130)
    if report and manifest["ticks"]:
        from cosim.analysis.report import write_report

        with console.status("writing the report (time series, tables, box plots, spectra, solve times)…"):
            path = write_report([run_dir])
        console.print(f"report: {path / 'index.html'} (open in a browser; {path / 'report.md'} beside it)",
                      highlight=False, soft_wrap=True)


def _print_story(run_dir: Path) -> None:
    """What the user just saw: who flew when, what switched and how the error answered, swaps, overruns."""
    from cosim.analysis.report import AnalysisError, load_run
    from cosim.analysis.story import story, story_column

    try:
        run = load_run(run_dir, only=story_column)
    except AnalysisError as exc:
        console.print(f"(no story: {exc})", highlight=False, soft_wrap=True)
        return
    console.print("[bold]what happened[/] (position error = true − reference; settled = median of each "
                  "phase's second half)", highlight=False)
    for line in story(run.ticks, run.events, run.manifest):
        console.print("  " + line, highlight=False, soft_wrap=True)


def _print_run_summary(run_dir: Path, manifest: dict, errors: dict) -> None:
    console.print(f"[bold]{manifest['run_id']}[/]  {manifest['status']}, {manifest['mode']}, "
                  f"{manifest['sim_time_s']:.2f} s simulated in {manifest['wall_time_s'] or 0:.2f} s "
                  f"(×{manifest['real_time_factor'] or 0:.1f} real time)")
    table = Table(title="controllers (* active at start)", title_justify="left")
    for col in ("controller", "proposals", "solve p50 ms", "p99 ms", "max ms", "overruns", "missed cycles",
                "invalid"):
        table.add_column(col, justify="right" if col != "controller" else "left")
    for name, t in manifest["timing"].items():
        active = "*" if name == manifest["controllers"]["active"] else ""
        table.add_row(name + active, str(t["proposals"]), f"{t['p50_ms']:.3f}", f"{t['p99_ms']:.3f}",
                      f"{t['max_ms']:.3f}", str(t["overruns"]), str(t["missed_cycles"]), str(t["invalid"]))
    console.print(table)
    if errors:
        err = Table(title="tracking error (true − reference, after 1 s)", title_justify="left")
        for col in ("axis", "median mm", "IQR mm", "RMS mm", "max |e| mm"):
            err.add_column(col, justify="right")
        for axis, e in errors.items():
            err.add_row(axis, f"{e['median_mm']:+.2f}", f"{e['iqr_mm']:.2f}", f"{e['rms_mm']:.2f}",
                        f"{e['max_abs_mm']:.2f}")
        console.print(err)
    console.print(f"run log: {run_dir}/ (ticks.parquet, events.jsonl, manifest.json)")
