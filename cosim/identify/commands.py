"""The identification pipeline as functions: :func:`identify_log` (read → residual → trace → add → what is left,
model and plant files), then :func:`write_outcome` (result.json and the report, once, when every stage is in);
:func:`run_identification` is the two. The ``cosim identify`` command line and its ``--closed-loop`` stage, which
fly the master, live a layer above in :mod:`cosim.closure`, which calls these in turn and is never called back.
Bad input raises ConfigError (one line naming file and field, exit 2).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cosim.config.errors import ConfigError
from cosim.console import StageHook

if TYPE_CHECKING:  # the heavy modules (CasADi models, matplotlib, torch) load when a command runs, not at import
    from cosim.config.environment import Environment
    from cosim.config.model_file import AugmentedModel
    from cosim.config.vehicle import Vehicle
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
    closed_loop: dict[str, Any] | None = None  # filled by cosim.closure (it flies the master, a layer above)
    seconds: dict[str, float] = field(default_factory=dict)
    inputs: tuple[str, str, str] = ("", "", "")  # log, vehicle file, environment file (for the report)

    @property
    def result(self) -> dict[str, Any]:
        """The DESIGN.md §3 identification result."""
        return self.identification.to_json()

    @property
    def document(self) -> dict[str, Any]:
        """What result.json and ``--json`` carry: the result, and the closed loop where it was flown."""
        return self.result | ({"closed_loop": self.closed_loop} if self.closed_loop is not None else {})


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


#: The stages of :func:`run_identification` as its ``stage`` hook names them (see :func:`identify_stages`).
STAGES = ("reading the log", "residual", "search over effect sets", "model file", "open-loop prediction",
          "residual GP", "report")


def identify_stages(gp: bool = True, report: bool = True) -> list[str]:
    """The stage names :func:`run_identification` reports with these options, in order."""
    return [s for s in STAGES if (gp or s != "residual GP") and (report or s != "report")]


def run_identification(log: str | Path, vehicle_file: str | Path, environment_file: str | Path,
                       map_file: str | Path | None = None, out_dir: str | Path | None = None, *,
                       report: bool = True, stage: StageHook | None = None, **options: Any) -> Outcome:
    """:func:`identify_log` (``options`` are its keywords), then :func:`write_outcome`: identification alone,
    without the closed loop (that is :func:`cosim.closure.commands.run_closure`)."""
    outcome = identify_log(log, vehicle_file, environment_file, map_file, out_dir, stage=stage, **options)
    write_outcome(outcome, report=report, stage=stage)
    return outcome


def identify_log(
    log: str | Path, vehicle_file: str | Path, environment_file: str | Path, map_file: str | Path | None = None,
    out_dir: str | Path | None = None, *, residual_options: ResidualOptions | None = None,
    select_options: SelectOptions | None = None, horizon_s: float = 0.5, gp: bool = True,
    gp_iterations: int = 60, gp_points: int = 500, gp_inducing: int = 64,
    stage: StageHook | None = None, time_range: tuple[float | None, float | None] = (None, None),
) -> Outcome:
    """Identify the effects the declared model lacks in ``log``; write model, plant and residual files and GP
    (result.json and the report wait for :func:`write_outcome`). ``stage(name)`` is called as each of
    :func:`identify_stages` but the report begins (a progress display); ``time_range`` (``--from``, ``--to``,
    s on the log's clock) crops the log before anything reads it."""
    from cosim.config.environment import load_environment
    from cosim.config.vehicle import load_vehicle
    from cosim.identify.logs import crop, read_log
    from cosim.identify.residual import compute_residual
    from cosim.identify.sanity import check_log
    from cosim.identify.select import identify

    clock = time.perf_counter()
    seconds: dict[str, float] = {}
    begin = stage or (lambda _name: None)

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        seconds[name] = now - clock
        clock = now

    log_path = Path(log)
    begin("reading the log")
    vehicle = load_vehicle(vehicle_file)
    env = load_environment(environment_file)
    flight = crop(read_log(log_path, map_file, vehicle, vehicle_file), *time_range)
    log_warnings = [*flight.warnings, *check_log(flight, vehicle)]
    begin("residual")
    residual = compute_residual(flight, vehicle, env, residual_options)
    lap("residual")
    begin("search over effect sets")
    ident = identify(residual, select_options)
    ident.warnings[:0] = log_warnings
    ident.warnings += thrust_map_note(ident, flight.provenance)
    ident.settings["time_range"] = {"from_s": time_range[0], "to_s": time_range[1], "first_s": float(flight.t[0]),
                                    "last_s": float(flight.t[-1]), "samples": len(flight)}
    if flight.provenance or flight.gaps:  # a native log: how it was read, and what it did not cover
        ident.settings["log"] = {"provenance": list(flight.provenance), "gaps": [list(g) for g in flight.gaps]}
    lap("selection")
    begin("model file")
    outcome = _write_model(ident, log_path, vehicle, vehicle_file, environment_file, out_dir)
    outcome.seconds = seconds
    begin("open-loop prediction")
    outcome.prediction = open_loop_errors(residual, vehicle, env, outcome.model, horizon_s)
    lap("prediction")
    if gp:
        begin("residual GP")
        _fit_gp(outcome, residual, vehicle, gp_iterations, gp_points, gp_inducing)
        lap("gp")
    return outcome


def thrust_map_note(ident: Identification, provenance: tuple[str, ...]) -> list[str]:
    """Where the rotor forces come from the log's commands through a motor model, a mass error reads the same, in
    translation, as that map's scale being off: say so, with the scale it would be."""
    model = next((line for line in provenance if line.startswith("motor model: ")), None)
    found = next((e for e in ident.effects if e.candidate.declaration.vehicle_field == "mass"), None)
    if model is None or found is None:
        return []
    mass, declared = float(found.params["mass"]), float(ident.residual.vehicle.mass)
    kind = model.removeprefix("motor model: ").split(";")[0].split(" (")[0]
    return [f"{found.candidate.key}: the rotor forces are the log's commands through the motor model ({kind}); in "
            f"translation rotors giving {declared / mass:.3g} of the thrust that model says read the same as a mass of "
            f"{mass:.4g} kg (declared {declared:.4g}): only a known mass or a thrust stand tells them apart"]


def write_outcome(outcome: Outcome, report: bool = True, stage: StageHook | None = None) -> None:
    """result.json (:attr:`Outcome.document`) and, with ``report``, the report: written once, after every stage
    (the closed loop included), so that no file is rewritten; ``stage("report")`` as the report begins."""
    outcome.files["result"].write_text(json.dumps(outcome.document, indent=2) + "\n")
    if report:
        (stage or (lambda _name: None))("report")
        start = time.perf_counter()
        write_outcome_report(outcome)
        outcome.seconds["report"] = time.perf_counter() - start


def _write_model(ident: Identification, log_path: Path, vehicle: Vehicle, vehicle_file: str | Path,
                 environment_file: str | Path, out_dir: str | Path | None) -> Outcome:
    """Model file, plant files and residual table under ``out_dir`` (default: a new directory); result.json's
    place among the files is kept for :func:`write_outcome`."""
    from cosim.config.model_file import write_model_file, write_plant_files
    from cosim.identify.augment import model_from_identification
    from cosim.identify.tables import write_residual_table

    out = Path(out_dir) if out_dir is not None else default_out_dir(log_path)
    out.mkdir(parents=True, exist_ok=True)
    model = model_from_identification(ident, vehicle_file, environment_file, log_path)
    files = {"model": write_model_file(model, out / "model.toml")}
    files.update(write_plant_files(model, vehicle, out))
    files["residual"] = write_residual_table(ident, out / "residual.parquet")
    files["result"] = out / "result.json"  # written by write_outcome, once every stage is in
    return Outcome(ident, model, out, files, inputs=(str(log_path), str(vehicle_file), str(environment_file)))


def _fit_gp(outcome: Outcome, residual: Residual, vehicle: Vehicle, iterations: int, points: int,
            inducing: int) -> None:
    """The residual GP over what the identified effects leave, saved as the one GP model file."""
    from cosim.gp.model_file import save_gp
    from cosim.identify.gp import fit_residual_gp

    log, vehicle_file, _ = outcome.inputs
    ident, files = outcome.identification, outcome.files
    remaining = residual.residual - ident.prediction(np.arange(len(residual.samples)))
    provenance = {"vehicle_file": vehicle_file, "source_log": log, "model_file": str(files["model"])}
    residual_gp, _ = fit_residual_gp(residual, remaining, iterations=iterations, max_points=points,
                                     inducing=inducing, provenance=provenance)
    files["gp"] = outcome.out_dir / "residual_gp.safetensors"  # the one GP model file: the GP-NMPC flies it as it is
    save_gp(residual_gp, files["gp"], vehicle, [Path(log)], "identify")
    outcome.gp_header = residual_gp.header


def write_outcome_report(outcome: Outcome) -> Path:
    """Write ``report.md`` (and figures) and ``report.html`` for ``outcome`` (reading its result.json), with its
    closed-loop figures where it has them."""
    from cosim.identify.report import ReportInputs, write_report

    log, vehicle_file, environment_file = outcome.inputs
    inputs = ReportInputs(Path(log).name, log, vehicle_file, environment_file, outcome.prediction,
                          outcome.gp_header, outcome.closed_loop, {k: v.name for k, v in outcome.files.items()})
    outcome.files["report"] = write_report(outcome.identification, inputs, outcome.out_dir)
    outcome.files["report_html"] = outcome.out_dir / "report.html"  # written beside it (cosim/identify/html_report.py)
    return outcome.files["report"]


def open_loop_errors(residual: Residual, vehicle: Vehicle, env: Environment, model: AugmentedModel,
                     horizon_s: float) -> dict[str, dict[str, PredictionError]]:
    """Open-loop position error over ``horizon_s`` of the declared and the augmented model, both attitudes."""
    from cosim.config.model_file import augmented_vehicle
    from cosim.identify.predict import predict, starts

    span = residual.t_end - residual.t_heldout_start
    start_idx = starts(residual, horizon_s, every_s=max(0.1, span / MAX_PREDICTION_STARTS))
    models = {"declared": (vehicle, env), "augmented": (augmented_vehicle(model, vehicle), model.environment)}
    return {name: predict(residual, v, e, start_idx, horizon_s) for name, (v, e) in models.items()}


def print_summary(outcome: Outcome) -> None:
    from rich.table import Table

    from cosim.console import console  # full width when stdout is not a terminal

    ident = outcome.identification
    for w in ident.warnings:  # first: they say how far to trust what follows
        console.print(f"[bold yellow]warning:[/] {w}", highlight=False, markup=True)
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
    if "report_html" in outcome.files:
        console.print(f"report: {outcome.files['report_html']} (open in a browser; report.md beside it)")
