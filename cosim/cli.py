"""``cosim`` command line. Bad input exits with code 2 and one line naming the file and field, no traceback."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from cosim.bus.credentials import cli_entries
from cosim.config.effects import Effects
from cosim.config.environment import load_environment
from cosim.config.errors import ConfigError
from cosim.config.loading import repo_root
from cosim.config.vehicle import default_vehicle_path, load_vehicle
from cosim.console import console, fail

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  help="Software-in-the-loop co-simulation of multirotors in confined spaces.")
_fail = fail


@app.command("build-fmu")
def build_fmu_cmd(
    force: Annotated[bool, typer.Option(help="rebuild even if the cached FMU is up to date")] = False,
    output: Annotated[Path | None, typer.Option(help="where to write the .fmu")] = None,
    reference: Annotated[bool, typer.Option(help="also rewrite fmus/reference/ and the SSP files")] = False,
) -> None:
    """Generate, compile and package the plant FMUs, FMI 2.0 and 3.0 (cached by a hash of their inputs)."""
    from cosim.fmu.build import DEFAULT_OUTPUT, FmuBuildError, ensure_fmu

    try:
        with console.status("building the plant FMU (CasADi → C → gcc)…"):
            path, rebuilt = ensure_fmu(output or DEFAULT_OUTPUT, force=force)
    except FmuBuildError as exc:
        raise _fail(str(exc), 1) from None
    console.print(f"{'built' if rebuilt else 'up to date'}: {path}")
    if reference:
        from cosim.fmu.products import write_products

        for written in write_products(path):
            console.print(f"wrote {written}")


_EFFECT_CHOICES = ["none", "all", *Effects.model_fields]


def _effects_from(names: list[str]) -> Effects:
    if "all" in names:
        return Effects.all_on()
    sections = {}
    for name in names:
        if name == "none":
            continue
        if name not in Effects.model_fields:
            raise _fail(f"--effect: unknown effect {name!r}; choose from {', '.join(_EFFECT_CHOICES)}")
        sections[name] = getattr(Effects(), name).model_copy(update={"enabled": True})
    return Effects(**sections)


def _parse_position(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(abs(v) < 1e6 for v in values):
        raise _fail(f"--position: expected three numbers 'x,y,z' in metres, got {text!r}")
    return values


@app.command()
def hover(
    vehicle: Annotated[Path, typer.Option(help="vehicle file (TOML)")] = default_vehicle_path(),
    environment: Annotated[Path, typer.Option(help="environment file (TOML)")] = (
        repo_root() / "scenarios" / "environments" / "wall.toml"
    ),
    position: Annotated[str, typer.Option(help="hover point x,y,z (m)")] = "1.0,0.0,0.6",
    duration: Annotated[float, typer.Option(min=0.04, max=3600.0, help="seconds of flight")] = 5.0,
    effect: Annotated[list[str] | None, typer.Option(help=f"effects to enable: {', '.join(_EFFECT_CHOICES)}")] = None,
    seed: Annotated[int, typer.Option(min=0, max=2**31 - 1)] = 0,
) -> None:
    """Fly a short hover with the baseline geometric controller in-process and print a summary."""
    from cosim.fmu.build import FmuBuildError, ensure_fmu
    from cosim.fmu.plant_fmu import FmuError
    from cosim.hover import fly_hover, summary_rows

    try:
        veh = load_vehicle(vehicle)
        load_environment(environment)  # bad files: one line, exit 2, before anything starts
    except ConfigError as exc:
        raise _fail(str(exc)) from None
    effects = _effects_from(effect or ["all"])
    point = _parse_position(position)
    try:
        with console.status("preparing the plant FMU…"):
            fmu_path, _ = ensure_fmu()
    except FmuBuildError as exc:
        raise _fail(str(exc), 1) from None
    enabled = [n for n in Effects.model_fields if getattr(effects, n).enabled]
    console.print(f"[bold]{veh.name}[/] hovering at {point} in {environment.name}; effects: {', '.join(enabled)}")
    try:
        with console.status(f"flying {duration:.1f} s…"):
            result = fly_hover(fmu_path, vehicle, environment, effects, point, duration, seed=seed)
    except ConfigError as exc:  # e.g. a hover point outside the room
        raise _fail(str(exc)) from None
    except FmuError as exc:
        raise _fail(f"plant FMU: {exc}", 1) from None
    table = Table(show_header=False, box=None)
    for label, value in summary_rows(result):
        table.add_row(f"[cyan]{label}[/]", value)
    console.print(table)


_MODES = ("lockstep", "realtime")


@app.command()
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
) -> None:
    """Fly a scenario: plant FMU + controller processes over Zenoh, deadlines enforced, run log written."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from cosim.bus.keys import check_name
    from cosim.bus.session import check_endpoint, exposure_error
    from cosim.master.loop import Master, RunError, RunOptions
    from cosim.master.outcome import exit_code
    from cosim.master.preflight import preflight
    from cosim.master.summary import tracking_error
    from cosim.scenario.schema import load_scenario

    if mode is not None and mode not in _MODES:
        raise _fail(f"--mode: expected one of {', '.join(_MODES)}, got {mode!r}")
    if fleet is not None and fleet not in ("zenoh", "inprocess"):
        raise _fail(f"--fleet: expected zenoh or inprocess, got {fleet!r}")
    if duration is not None and not (0 < duration <= 86400):
        raise _fail(f"--duration: expected 0 < S <= 86400, got {duration}")
    try:
        if run_id is not None:
            check_name(run_id, "--run-id")
        if listen is not None:
            check_endpoint(listen)
            exposed = exposure_error(listen)
            if exposed and not insecure:
                raise ValueError(f"--listen: {exposed}")
    except ValueError as exc:
        raise _fail(str(exc)) from None
    try:
        sc = load_scenario(scenario)
        tls = _tls(tls_config)
        if listen is not None and listen.startswith("tls/") and tls is None:
            raise ConfigError("a tls/ endpoint needs --tls-config FILE (see docs/remote.md)", field="--listen")
        preflight(sc, scenario, out, run_id)  # controllers, params, model files, --out: before anything starts
    except ConfigError as exc:
        raise _fail(str(exc)) from None
    # Redrawing holds the GIL: in realtime, 2 Hz (rich's default 10 Hz put a miss every 100 ms on a 2-core machine).
    realtime = (mode or sc.timing.mode) == "realtime"
    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                        TimeRemainingColumn(), console=console, transient=True,
                        refresh_per_second=2 if realtime else 10)
    with progress:
        task = progress.add_task(f"{sc.name}", total=1.0, info="starting controllers…")

        def on_progress(done: int, total: int, status: dict) -> None:
            progress.update(task, completed=done / total,
                            info=f"t={status['t']:.1f} s active={status['active']} overruns={status['overruns']}")

        try:
            master = Master(sc, RunOptions(mode=mode, duration=duration, runs_dir=out, run_id=run_id, listen=listen,
                                           tls=tls, progress=on_progress, rt_priority=rt_priority, fleet=fleet))
        except RunError as exc:
            raise _fail(str(exc), exit_code(exc.status)) from None
        console.print(f"run [bold]{master.run_id}[/] → {master.run_dir}/", highlight=False, soft_wrap=True)
        try:
            manifest = master.run()
        except RunError as exc:
            raise _fail(str(exc), exit_code(exc.status)) from None
    _print_run_summary(master.run_dir, manifest, tracking_error(master.run_dir) if manifest["ticks"] else {})
    if manifest["ticks"]:
        _print_story(master.run_dir)
    if manifest["status"] == "interrupted":
        raise typer.Exit(130)
    if report and manifest["ticks"]:
        from cosim.analysis.report import write_report

        with console.status("writing the report (time series, tables, box plots, spectra, solve times)…"):
            path = write_report([master.run_dir])
        console.print(f"report: {path / 'index.html'} (open in a browser; {path / 'report.md'} beside it)",
                      highlight=False, soft_wrap=True)
    if manifest["status"] not in ("completed", "stopped"):
        console.print(f"[bold red]run ended early[/] ({manifest['status']}): {manifest['stop_reason']} "
                      "(recorded up to there)")
        raise typer.Exit(exit_code(manifest["status"]))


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


def _tls(path: Path | None) -> dict | None:
    from cosim.bus.remote import load_tls_entries

    return load_tls_entries(path) if path is not None else None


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


def _running_manifest(run: str, runs_dir: Path) -> dict:
    import json

    path = runs_dir / run / "manifest.json"
    if not path.exists():
        raise _fail(f"{path}: no such run (looked in --runs-dir {runs_dir})")
    try:
        manifest: dict = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise _fail(f"{path}: unreadable manifest ({exc})") from None
    return manifest


def _query_status(manifest: dict, timeout: float = 2.0, tls: dict | None = None,
                  auth: dict | None = None) -> dict | None:
    import json

    from cosim.bus.keys import status_key
    from cosim.bus.session import open_session

    session = open_session(connect=[manifest["endpoint"]], tls=tls, auth=auth)
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for reply in session.get(status_key(manifest["run_id"]), timeout=0.5):
                if reply.ok is not None:
                    result: dict = json.loads(bytes(reply.ok.payload))
                    return result
            time.sleep(0.05)
        return None
    finally:
        session.close()


@app.command()
def status(
    run: Annotated[str, typer.Argument(help="run id")],
    runs_dir: Annotated[Path, typer.Option(help="where the runs are")] = Path("runs"),
    tls_config: Annotated[Path | None, typer.Option(help="Zenoh TLS settings (JSON) for a tls/ run")] = None,
) -> None:
    """Live tick, active controller and overruns of a running run (or the final numbers of a finished one)."""
    manifest = _running_manifest(run, runs_dir)
    try:
        tls, auth = _tls(tls_config), cli_entries(runs_dir / run)
    except ConfigError as exc:
        raise _fail(str(exc)) from None
    if manifest["status"] != "running":
        console.print(f"{run}: {manifest['status']}, {manifest.get('ticks', 0)} ticks, "
                      f"active at end {manifest['controllers'].get('active_at_end')}")
        for name, t in manifest.get("timing", {}).items():
            p50, p99 = (math.nan if t[k] is None else t[k] for k in ("p50_ms", "p99_ms"))  # null: no proposal
            console.print(f"  {name}: p50 {p50:.3f} ms, p99 {p99:.3f} ms, overruns {t['overruns']}")
        return
    live = _query_status(manifest, tls=tls, auth=auth)
    if live is None:
        raise _fail(f"{run}: manifest says running but the master at {manifest['endpoint']} does not answer", 1)
    console.print(f"{run}: tick {live['tick']} (t = {live['t']:.2f} s), active {live['active']}, "
                  f"overruns {live['overruns']}, mode {live['mode']}")


@app.command()
def swap(
    run: Annotated[str, typer.Argument(help="run id")],
    controller: Annotated[str, typer.Argument(help="controller to make active")],
    runs_dir: Annotated[Path, typer.Option(help="where the runs are")] = Path("runs"),
    tls_config: Annotated[Path | None, typer.Option(help="Zenoh TLS settings (JSON) for a tls/ run")] = None,
) -> None:
    """Make CONTROLLER the active one at the next tick of a running run."""
    from cosim.bus.keys import control_key
    from cosim.bus.messages import ControlMsg, encode
    from cosim.bus.session import open_session

    manifest = _running_manifest(run, runs_dir)
    if manifest["status"] != "running":
        raise _fail(f"{run}: not running (status {manifest['status']})")
    names = [c["name"] for c in manifest["controllers"]["all"]]
    if controller not in names:
        raise _fail(f"controller {controller!r} is not in run {run} (has: {', '.join(names)})")
    try:
        tls, auth = _tls(tls_config), cli_entries(runs_dir / run)
    except ConfigError as exc:
        raise _fail(str(exc)) from None
    session = open_session(connect=[manifest["endpoint"]], tls=tls, auth=auth)
    try:
        pub = session.declare_publisher(control_key(run))
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            pub.put(encode(ControlMsg(run, 0, 0.0, 1, "swap", {"controller": controller})))
            live = _query_status(manifest, timeout=0.5, tls=tls, auth=auth)
            if live is not None and live["active"] == controller:
                console.print(f"{run}: active controller is now {controller} (tick {live['tick']})")
                return
            time.sleep(0.1)
    finally:
        session.close()
    raise _fail(f"{run}: the master did not confirm the swap to {controller} within 5 s "
                "(is that controller connected? see events.jsonl)", 1)


@app.command()
def stop(
    run: Annotated[str, typer.Argument(help="run id")],
    runs_dir: Annotated[Path, typer.Option(help="where the runs are")] = Path("runs"),
    tls_config: Annotated[Path | None, typer.Option(help="Zenoh TLS settings (JSON) for a tls/ run")] = None,
    timeout: Annotated[float, typer.Option(help="seconds to wait for the run to end")] = 10.0,
) -> None:
    """End a running run at its next tick (recorded as "stopped"; children stopped, log kept)."""
    from cosim.bus.keys import control_key
    from cosim.bus.messages import ControlMsg, encode
    from cosim.bus.session import open_session

    manifest = _running_manifest(run, runs_dir)
    if manifest["status"] != "running":
        raise _fail(f"{run}: not running (status {manifest['status']})")
    try:
        tls, auth = _tls(tls_config), cli_entries(runs_dir / run)
    except ConfigError as exc:
        raise _fail(str(exc)) from None
    session = open_session(connect=[manifest["endpoint"]], tls=tls, auth=auth)
    try:
        pub = session.declare_publisher(control_key(run))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            pub.put(encode(ControlMsg(run, 0, 0.0, 1, "stop_run", {})))
            time.sleep(0.2)
            if _running_manifest(run, runs_dir)["status"] != "running":
                console.print(f"{run}: stopped")
                return
    finally:
        session.close()
    raise _fail(f"{run}: the master did not stop within {timeout:.0f} s (see events.jsonl)", 1)


def _register_optional() -> None:
    """Commands whose modules import heavy libraries (torch) load them only when invoked."""
    from cosim.analysis.commands import compare_cmd, report_cmd
    from cosim.closure.commands import identify_cmd
    from cosim.gp.commands import train_gp_cmd
    from cosim.sweep.commands import sweep_cmd
    from cosim.timing.commands import bench_app

    app.command("train-gp")(train_gp_cmd)
    app.command("identify")(identify_cmd)
    app.command("report")(report_cmd)
    app.command("compare")(compare_cmd)
    app.command("sweep")(sweep_cmd)
    app.add_typer(bench_app, name="bench")  # cosim bench compare | history | set-baseline


_register_optional()


def main() -> None:
    app()


if __name__ == "__main__":
    main()
