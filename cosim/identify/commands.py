"""``cosim identify LOG --vehicle V.toml --env E.toml [--map M.toml] [--json] [--out DIR]``.

:func:`run_identification` is the whole pipeline as a function (read → residual → trace → add → report →
what is left); :func:`identify_cmd` is its command line. Bad input prints one line
``error: <file>: <column/field>: <what>`` and exits with code 2.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import typer

from cosim.config.errors import ConfigError, config_errors_exit
from cosim.physics import registry

if TYPE_CHECKING:  # the heavy modules (CasADi models, matplotlib, torch) load when a command runs, not at import
    from cosim.config.environment import Environment
    from cosim.config.vehicle import Vehicle
    from cosim.identify.model_file import AugmentedModel
    from cosim.identify.predict import PredictionError
    from cosim.identify.residual import Residual, ResidualOptions
    from cosim.identify.select import Identification, SelectOptions


#: Open-loop prediction starts spread over the held-out part (at most; at least 0.1 s apart).
MAX_PREDICTION_STARTS = 80


@dataclass
class Outcome:
    """Everything one identification produced (files are under ``out_dir``)."""

    identification: Identification
    model: AugmentedModel
    out_dir: Path
    files: dict[str, Path] = field(default_factory=dict)
    prediction: dict[str, dict[str, PredictionError]] = field(default_factory=dict)
    gp_header: dict[str, Any] | None = None
    closed_loop: dict[str, Any] | None = None
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def result(self) -> dict[str, Any]:
        """The DESIGN.md §3 identification result."""
        return self.identification.to_json()


def default_out_dir(log: Path) -> Path:
    """A new directory per run, never an earlier one: ``runs/<id>/identify-<time>[-k]`` for a run log, else
    ``identify/<log stem>-<time>[-k]`` in the working directory."""
    run_dir = log if log.is_dir() else log.parent
    parent, stem = (run_dir, "identify") if (run_dir / "manifest.json").exists() else (Path("identify"), log.stem)
    base = f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    for k in range(1000):
        path = parent / (base if k == 0 else f"{base}-{k}")
        try:
            path.mkdir(parents=True, exist_ok=False)
            return path
        except FileExistsError:
            continue
    raise ConfigError("cannot find a new output directory name", path=parent)


def run_identification(
    log: str | Path, vehicle_file: str | Path, environment_file: str | Path, map_file: str | Path | None = None,
    out_dir: str | Path | None = None, *, residual_options: ResidualOptions | None = None,
    select_options: SelectOptions | None = None, horizon_s: float = 0.5, gp: bool = True,
    gp_iterations: int = 60, gp_points: int = 500, gp_inducing: int = 64, report: bool = True,
    closed_loop: str | Path | None = None,
) -> Outcome:
    """Identify the effects the declared model lacks in ``log`` and write model file, report and GP."""
    from cosim.config.environment import load_environment
    from cosim.config.vehicle import load_vehicle
    from cosim.identify.logs import read_log
    from cosim.identify.model_file import model_from_identification, write_model_file, write_plant_files
    from cosim.identify.report import ReportInputs, write_report
    from cosim.identify.residual import compute_residual
    from cosim.identify.sanity import check_log
    from cosim.identify.select import identify
    from cosim.identify.tables import write_residual_table

    clock = time.perf_counter()
    seconds: dict[str, float] = {}

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        seconds[name] = now - clock
        clock = now

    log_path = Path(log)
    vehicle = load_vehicle(vehicle_file)
    env = load_environment(environment_file)
    flight = read_log(log_path, map_file, vehicle)
    log_warnings = check_log(flight, vehicle)
    residual = compute_residual(flight, vehicle, env, residual_options)
    lap("residual")
    ident = identify(residual, select_options)
    ident.warnings[:0] = log_warnings
    lap("selection")
    out = Path(out_dir) if out_dir is not None else default_out_dir(log_path)
    out.mkdir(parents=True, exist_ok=True)
    model = model_from_identification(ident, vehicle_file, environment_file, log_path)
    files = {"model": write_model_file(model, out / "model.toml")}
    files.update(write_plant_files(model, vehicle, out))
    files["residual"] = write_residual_table(ident, out / "residual.parquet")
    result_path = out / "result.json"
    result_path.write_text(json.dumps(ident.to_json(), indent=2) + "\n")
    files["result"] = result_path
    outcome = Outcome(ident, model, out, files, seconds=seconds)
    outcome.prediction = open_loop_errors(residual, vehicle, env, model, horizon_s)
    lap("prediction")
    if gp:
        from cosim.gp.model_file import save_gp
        from cosim.identify.gp import fit_residual_gp

        remaining = residual.residual - ident.prediction(np.arange(len(residual.samples)))
        provenance = {"vehicle_file": str(vehicle_file), "source_log": str(log_path),
                      "model_file": str(files["model"])}
        residual_gp, _ = fit_residual_gp(residual, remaining, iterations=gp_iterations, max_points=gp_points,
                                         inducing=gp_inducing, provenance=provenance)
        files["gp"] = out / "residual_gp.safetensors"  # the one GP model file: the GP-NMPC flies it as it is
        save_gp(residual_gp, files["gp"], vehicle, [Path(log_path)], "identify")
        outcome.gp_header = residual_gp.header
        lap("gp")
    if closed_loop is not None:
        outcome.closed_loop = fly_closed_loop(Path(closed_loop), vehicle, env, model, out, log_path, map_file)
        lap("closed_loop")
    if report:
        inputs = ReportInputs(log_path.name, str(log_path), str(vehicle_file), str(environment_file),
                              outcome.prediction, outcome.gp_header, outcome.closed_loop,
                              {k: v.name for k, v in files.items()})
        files["report"] = write_report(ident, inputs, out)
        lap("report")
    return outcome


def open_loop_errors(residual: Residual, vehicle: Vehicle, env: Environment, model: AugmentedModel,
                     horizon_s: float) -> dict[str, dict[str, PredictionError]]:
    """Open-loop position error over ``horizon_s`` of the declared and the augmented model, both attitudes."""
    from cosim.identify.model_file import augmented_vehicle
    from cosim.identify.predict import predict, starts

    span = residual.t_end - residual.t_heldout_start
    start_idx = starts(residual, horizon_s, every_s=max(0.1, span / MAX_PREDICTION_STARTS))
    models = {"declared": (vehicle, env), "augmented": (augmented_vehicle(model, vehicle), model.environment)}
    return {name: predict(residual, v, e, start_idx, horizon_s) for name, (v, e) in models.items()}


# --- closed loop: fly a scenario on the declared and on the augmented plant ----------------------------------

#: The deterministic effect sections, which the closed loop takes from the model (the effect registry's).
_MODEL_SECTIONS = tuple(e.name for e in registry.deterministic())


def fly_closed_loop(scenario_path: Path, vehicle: Vehicle, env: Environment, model: AugmentedModel, out: Path,
                    log_path: Path, map_file: str | Path | None = None) -> dict[str, Any]:
    """Fly ``scenario_path`` with the master twice: plant = declared model, plant = augmented model.

    Both keep the scenario's stochastic sections (turbulence, noise) and events; the deterministic effect
    sections come from the model. Reports each run's tracking error and, where the log has the same time base,
    its RMS position difference from the log (a replay: the augmented plant should reproduce the flight).
    """
    from cosim.identify.logs import read_log
    from cosim.identify.model_file import AugmentedModel, augmented_vehicle, model_effects, vehicle_toml
    from cosim.master.loop import Master, RunOptions
    from cosim.master.recorder import load_ticks
    from cosim.master.summary import tracking_error
    from cosim.scenario.schema import load_scenario, scenario_from_dict

    scenario = load_scenario(scenario_path)
    declared = AugmentedModel(format="cosim-augmented-model/1", environment=env)
    runs_dir = out / "closed_loop"
    runs_dir.mkdir(parents=True, exist_ok=True)
    logged = read_log(log_path, map_file)
    result: dict[str, Any] = {"scenario": str(scenario_path)}
    for name, m, v in (("declared", declared, vehicle), ("augmented", model, augmented_vehicle(model, vehicle))):
        vehicle_path = runs_dir / f"{name}_vehicle.toml"
        vehicle_path.write_text(vehicle_toml(v))
        effects = model_effects(m, v).model_dump()
        data = scenario.model_dump(mode="json")
        for section in _MODEL_SECTIONS:
            data["effects"][section] = effects[section]
        data["vehicle"] = str(vehicle_path.resolve())
        data["environment"] = str(scenario.environment_path)
        data["name"] = f"{scenario.name}-{name}"
        variant = scenario_from_dict(data, base_dir=scenario_path.parent, path=scenario_path)
        master = Master(variant, RunOptions(runs_dir=runs_dir, run_id=f"{name}"))
        master.run()
        ticks = load_ticks(master.run_dir)
        err = tracking_error(master.run_dir)
        entry: dict[str, Any] = {"run": str(master.run_dir),
                                 "tracking_rms_mm": [round(err[a]["rms_mm"], 2) for a in "xyz"]}
        t = ticks["t"].to_numpy()
        if len(t) > 1 and abs(float(np.median(np.diff(t))) - float(np.median(np.diff(logged.t)))) < 1e-9:
            p = ticks[["px", "py", "pz"]].to_numpy()
            q = np.column_stack([np.interp(t, logged.t, logged.p[:, j]) for j in range(3)])
            inside = (t >= logged.t[0]) & (t <= logged.t[-1])
            entry["rms_difference_from_log_mm"] = [round(1000 * float(np.sqrt(np.mean((p - q)[inside, j] ** 2))), 2)
                                                   for j in range(3)]
        result[name] = entry
    return result


def _print_summary(outcome: Outcome) -> None:
    from rich.table import Table

    from cosim.console import console  # full width when stdout is not a terminal

    ident = outcome.identification
    if not ident.effects:
        console.print("[bold]no significant effect[/]: the declared model explains the log")
    table = Table(title="effects found (held-out share)", show_lines=False)
    for col in ("effect", "where", "parameters ± stderr", "share"):
        table.add_column(col)
    for e in ident.effects:
        where = e.candidate.surface or (f"rotor {e.candidate.rotor}" if e.candidate.rotor else "")
        params = ", ".join(f"{k} = {v:.4g} ± {se:.2g}" for (k, v), se in zip(e.params.items(), e.stderr))
        table.add_row(e.name, where, params, f"{e.explained_fraction:.1%}")
    if ident.effects:
        console.print(table)
    rms = Table(title="held-out residual RMS")
    rms.add_column("")
    for a in ident.rmse_before:
        rms.add_column(a, justify="right")
    rms.add_row("declared", *(f"{v:.4g}" for v in ident.rmse_before.values()))
    rms.add_row("augmented", *(f"{v:.4g}" for v in ident.rmse_after.values()))
    console.print(rms)
    for name, per in outcome.prediction.items():
        err = per["measured"]
        console.print(f"0.5 s open-loop position error, {name} model (measured attitude): "
                      + " / ".join(f"{1000 * v:.1f}" for v in err.final) + " mm")
    console.print(f"wrote {outcome.out_dir}/ (" + ", ".join(p.name for p in outcome.files.values()) + ")")


def identify_cmd(
    log: Annotated[Path, typer.Argument(help="measured flight log: CSV, Parquet or a run directory")],
    vehicle: Annotated[Path, typer.Option("--vehicle", help="declared vehicle file (TOML)")],
    env: Annotated[Path, typer.Option("--env", help="declared environment file (TOML)")],
    map_file: Annotated[Path | None, typer.Option("--map", help="mapping file for a foreign log (TOML)")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="print the identification result as JSON only")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="output directory (model, report, GP)")] = None,
    min_explained: Annotated[float, typer.Option(min=0.0, max=1.0, help="held-out share a term must explain")] = 0.05,
    window: Annotated[float, typer.Option(min=0.01, max=5.0, help="differentiation window, s")] = 0.2,
    gp: Annotated[bool, typer.Option("--gp/--no-gp", help="fit the residual GP")] = True,
    closed_loop: Annotated[Path | None, typer.Option("--closed-loop", help="scenario to fly on both plants")] = None,
) -> None:
    """Find the residual, trace it to effects the declared model lacks, add them, report before/after."""
    from cosim.identify.residual import ResidualOptions
    from cosim.identify.select import SelectOptions

    with config_errors_exit():
        try:
            outcome = run_identification(
                log, vehicle, env, map_file, out, residual_options=ResidualOptions(window_s=window),
                select_options=SelectOptions(min_explained=min_explained), gp=gp, closed_loop=closed_loop)
        except ValueError as exc:  # e.g. an unusable combination of options
            raise ConfigError(str(exc), path=log) from None
    if json_out:
        sys.stdout.write(json.dumps(outcome.result) + "\n")
    else:
        _print_summary(outcome)


def main() -> None:  # pragma: no cover - `python -m cosim.identify.commands`
    typer.run(identify_cmd)


if __name__ == "__main__":  # pragma: no cover
    main()
