"""``cosim train-gp RUN... -o MODEL``: learn the nominal model's residual from run logs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, TextColumn, TimeRemainingColumn
from rich.table import Table

from cosim.config.errors import ConfigError
from cosim.config.vehicle import Vehicle
from cosim.console import console, fail, progress_bar


def _vehicle_of(run: Path) -> Vehicle:
    manifest = run / "manifest.json"
    if not manifest.is_file():
        raise ConfigError("not a run directory (no manifest.json)", path=run)
    try:
        return Vehicle.model_validate(json.loads(manifest.read_text())["scenario"]["vehicle_model"])
    except (KeyError, ValueError) as exc:  # pydantic's ValidationError is a ValueError
        raise ConfigError(f"manifest has no valid scenario.vehicle_model ({exc})", path=manifest) from None


def train_gp_cmd(
    runs: Annotated[list[Path], typer.Argument(help="run directories (runs/<run_id>) to learn from")],
    output: Annotated[Path, typer.Option("-o", "--output", help="GP model file to write")],
    feature_set: Annotated[str, typer.Option(
        help="position | minimized | extended, or a set defined in --feature-sets")] = "position",
    feature_sets: Annotated[Path | None, typer.Option(
        help="TOML file of more feature sets ([sets.NAME] features = [...], targets = [...])")] = None,
    inducing: Annotated[int, typer.Option(min=4, max=2000, help="inducing points per output")] = 100,
    iters: Annotated[int, typer.Option(min=1, max=5000, help="Adam iterations per output")] = 300,
    stride: Annotated[int, typer.Option(min=1, max=500, help="control periods per residual sample (window)")] = 100,
    min_lengthscale: Annotated[float, typer.Option(
        min=0.0, max=10.0, help="lower bound of the position features' lengthscales, m (0: none)")] = 0.1,
    min_gain: Annotated[float, typer.Option(
        min=0.0, max=1.0, help="held-out RMSE reduction an output needs to be used by the NMPC")] = 0.05,
    hyper_spacing: Annotated[float, typer.Option(
        min=0.0, max=10.0, help="s between the samples the hyperparameters are fitted on (0: every sample); "
        "above the turbulence's correlation time, so that it is not learned as structure")] = 0.4,
) -> None:
    """Train one sparse GP per residual output (held-out RMSE printed) and save the model file.

    The defaults are the recipe measured on every proximity case of docs/gp_nmpc.md (0.4 s windows, a 0.1 m
    lengthscale floor, hyperparameters on samples 0.4 s apart): a run needs ~12 s of data after settling."""
    from cosim.gp.dataset import build_dataset
    from cosim.gp.model_file import save_gp
    from cosim.gp.train import train_gp

    try:
        vehicles = [_vehicle_of(r) for r in runs]
        if any(v != vehicles[0] for v in vehicles[1:]):
            raise ConfigError("runs were flown with different vehicles", path=runs[0])
        data = build_dataset(runs, vehicles[0], feature_set, stride, sets_file=feature_sets)
    except (ConfigError, FileNotFoundError, KeyError) as exc:
        raise fail(str(exc)) from None
    console.print(f"{len(data.features)} samples, features {data.feature_names}, targets {data.target_names}")
    with progress_bar(TextColumn("training"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                      TimeRemainingColumn()) as progress:
        task = progress.add_task("train", total=1.0)
        try:
            model, report = train_gp(data, inducing, iters, min_position_lengthscale=min_lengthscale, min_gain=min_gain,
                                     hyper_spacing_s=hyper_spacing,
                                     progress=lambda d, t: progress.update(task, completed=d / t))
        except ValueError as exc:
            raise fail(str(exc)) from None
    save_gp(model, output, vehicles[0], runs, feature_set)
    if hyper_spacing:
        console.print(f"hyperparameters fitted on {report['hyperparameter_samples']} samples "
                      f"{hyper_spacing} s apart, the posterior on all {report['train']}")
    table = Table(title=f"held-out residual RMS ({report['heldout']} samples)", title_justify="left")
    for col in ("output", "nominal", "with GP", "reduction", "used by the NMPC"):
        table.add_column(col, justify="right")
    for name, before in report["rmse_before"].items():
        after = report["rmse_after"][name]
        table.add_row(name, f"{before:.4f}", f"{after:.4f}", f"{100 * (1 - after / before):.0f} %" if before else "-",
                      "yes" if name in report["used"] else "no (no gain)")
    console.print(table)
    console.print(f"model: {output}")
