"""``cosim build-fmu`` and ``cosim hover``: the plant on its own (build it, fly a short hover in-process)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from cosim.config.effects import Effects
from cosim.config.environment import load_environment
from cosim.config.errors import ConfigError
from cosim.config.loading import repo_root
from cosim.config.vehicle import default_vehicle_path, load_vehicle
from cosim.console import console, fail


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
        raise fail(str(exc), 1) from None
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
            raise fail(f"--effect: unknown effect {name!r}; choose from {', '.join(_EFFECT_CHOICES)}")
        sections[name] = getattr(Effects(), name).model_copy(update={"enabled": True})
    return Effects(**sections)


def _parse_position(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(abs(v) < 1e6 for v in values):
        raise fail(f"--position: expected three numbers 'x,y,z' in metres, got {text!r}")
    return values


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
    from cosim.hover import fly_hover, summary_rows
    from cosim.plant.protocol import FmuError

    try:
        veh = load_vehicle(vehicle)
        load_environment(environment)  # bad files: one line, exit 2, before anything starts
    except ConfigError as exc:
        raise fail(str(exc)) from None
    effects = _effects_from(effect or ["all"])
    point = _parse_position(position)
    try:
        with console.status("preparing the plant FMU…"):
            fmu_path, _ = ensure_fmu()
    except FmuBuildError as exc:
        raise fail(str(exc), 1) from None
    enabled = [n for n in Effects.model_fields if getattr(effects, n).enabled]
    console.print(f"[bold]{veh.name}[/] hovering at {point} in {environment.name}; effects: {', '.join(enabled)}")
    try:
        with console.status(f"flying {duration:.1f} s…"):
            result = fly_hover(fmu_path, vehicle, environment, effects, point, duration, seed=seed)
    except ConfigError as exc:  # e.g. a hover point outside the room
        raise fail(str(exc)) from None
    except FmuError as exc:
        raise fail(f"plant FMU: {exc}", 1) from None
    table = Table(show_header=False, box=None)
    for label, value in summary_rows(result):
        table.add_row(f"[cyan]{label}[/]", value)
    console.print(table)
