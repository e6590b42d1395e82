"""SSP parameter sets and packages (SSP 1.0, as FMPy's ``fmpy.ssp`` and OMSimulator read them).

* ``fmus/ssp/vehicles/<vehicle>.ssv`` and ``fmus/ssp/environments/<environment>.ssv``: one parameter set per
  shipped TOML file, written from it through the same mapping the master uses (``cosim.config.fmu_parameters``).
  A vehicle's set also starts its rotor inputs and initial rotor forces at its hover forces, so the FMU
  hovers with it alone.
* ``fmus/build/ssp/<vehicle>.ssp``: the FMI 2.0 FMU as component ``plant`` of a one-component system, bound
  to the vehicle's set at system level (parameter names qualified as ``plant.<variable>``), with the
  position outputs and rotor 1's force as connectors. Built beside the FMU, keyed by its hash and the set's text.
"""

from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

from cosim.config.environment import load_environment
from cosim.config.fmu_parameters import Value, environment_parameters, physics_baseline, vehicle_parameters
from cosim.config.loading import repo_root
from cosim.config.vehicle import Vehicle, load_vehicle
from cosim.fmu.units import SI_BASE
from cosim.fmu.variables import BY_NAME
from cosim.physics.params import MAX_ROTORS

SSP_DIR = repo_root() / "fmus" / "ssp"
SCENARIOS = repo_root() / "scenarios"
COMPONENT = "plant"
NS = ('xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
      'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
      'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"')
CONNECTORS = {"true_px": "m", "true_py": "m", "true_pz": "m", "gamma1": "N"}


def vehicle_set(vehicle: Vehicle) -> dict[str, Value]:
    """The vehicle's parameters plus hover starts for its rotor inputs and initial rotor forces."""
    hover = list(vehicle.hover_forces()) + [0.0] * (MAX_ROTORS - vehicle.n_rotors)
    out = vehicle_parameters(vehicle)
    for i, f in enumerate(hover, start=1):
        out[f"f_cmd[{i}]"] = float(f)
        out[f"initial.gamma{i}"] = float(f)
    return out


def _units_xml(units: set[str], indent: str) -> list[str]:
    lines = [f"{indent}<ssc:Unit name={quoteattr(u)}><ssc:BaseUnit"
             + "".join(f' {b}="{e}"' for b, e in SI_BASE[u].items()) + "/></ssc:Unit>" for u in sorted(units)]
    return lines


def ssv_text(name: str, values: dict[str, Value], description: str) -> str:
    """A ``ParameterSet`` of FMU variables, names qualified by the component."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f"<ssv:ParameterSet {NS} version=\"1.0\" name={quoteattr(name)} description={quoteattr(description)}>",
             "  <ssv:Parameters>"]
    units: set[str] = set()
    for var, value in values.items():
        v = BY_NAME[var]
        if v.type == "Real":
            units.add(v.unit)
            body = f'<ssv:Real value="{float(value)!r}" unit={quoteattr(v.unit)}/>'
        elif v.type == "Integer":
            body = f'<ssv:Integer value="{int(value)}"/>'
        else:
            body = f'<ssv:Boolean value="{"true" if value else "false"}"/>'
        lines.append(f'    <ssv:Parameter name={quoteattr(f"{COMPONENT}.{var}")}>{body}</ssv:Parameter>')
    lines += ["  </ssv:Parameters>", "  <ssv:Units>", *_units_xml(units, "    "), "  </ssv:Units>",
              "</ssv:ParameterSet>", ""]
    return "\n".join(lines)


def parameter_sets() -> dict[Path, str]:
    """Every .ssv to ship (path -> text), from the vehicle and environment TOML files."""
    out: dict[Path, str] = {}
    for toml in sorted((SCENARIOS / "vehicles").glob("*.toml")):
        text = ssv_text(toml.stem, vehicle_set(load_vehicle(toml)), f"vehicle from scenarios/vehicles/{toml.name}")
        out[SSP_DIR / "vehicles" / f"{toml.stem}.ssv"] = text
    for toml in sorted((SCENARIOS / "environments").glob("*.toml")):
        # Complete geometry: an unbounded floor or a missing ceiling is stated (far away), not left out.
        geometry = ("floor.z", "floor.x_min", "floor.x_max", "floor.y_min", "floor.y_max", "ceiling.z")
        values = {k: physics_baseline()[k] for k in geometry} | environment_parameters(load_environment(toml))
        out[SSP_DIR / "environments" / f"{toml.stem}.ssv"] = ssv_text(
            toml.stem, values, f"environment from scenarios/environments/{toml.name}")
    return out


def write_parameter_sets() -> list[Path]:
    written = []
    for path, text in parameter_sets().items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        written.append(path)
    return written


def ssd_text(vehicle: str) -> str:
    connectors = [f'          <ssd:Connector name="{c}" kind="output"><ssc:Real unit="{u}"/></ssd:Connector>'
                  for c, u in CONNECTORS.items()]
    return "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<ssd:SystemStructureDescription {NS} version="1.0" name="{vehicle}">',
        f'  <ssd:System name="{vehicle}" description="the multirotor plant FMU with the {vehicle} parameter set">',
        "    <ssd:ParameterBindings>",
        f'      <ssd:ParameterBinding source="resources/{vehicle}.ssv"/>',
        "    </ssd:ParameterBindings>",
        "    <ssd:Elements>",
        f'      <ssd:Component name="{COMPONENT}" type="application/x-fmu-sharedlibrary"'
        ' source="resources/Multirotor.fmu">',
        "        <ssd:Connectors>", *connectors, "        </ssd:Connectors>",
        "      </ssd:Component>",
        "    </ssd:Elements>",
        "  </ssd:System>",
        "  <ssd:Units>", *_units_xml(set(CONNECTORS.values()), "    "), "  </ssd:Units>",
        '  <ssd:DefaultExperiment startTime="0" stopTime="10"/>',
        "</ssd:SystemStructureDescription>", ""])


def ensure_ssp(vehicle: str, fmu_path: Path) -> Path:
    """``fmus/build/ssp/<vehicle>.ssp`` (FMU + the shipped vehicle set), rebuilt when either changes."""
    ssv = SSP_DIR / "vehicles" / f"{vehicle}.ssv"
    ssd = ssd_text(vehicle)
    digest = hashlib.sha256(fmu_path.read_bytes() + ssv.read_bytes() + ssd.encode()).hexdigest()
    out = fmu_path.parent / "ssp" / f"{vehicle}.ssp"
    stamp = out.with_name(out.name + ".inputs-sha256")
    if out.exists() and stamp.exists() and stamp.read_text().strip() == digest:
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_suffix(".ssp.partial")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.write(ssv, f"resources/{vehicle}.ssv")
        z.write(fmu_path, "resources/Multirotor.fmu")
    partial.replace(out)
    stamp.write_text(digest + "\n")
    return out
