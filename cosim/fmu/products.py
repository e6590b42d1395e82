"""Everything shipped beside the FMU that is generated from it or from the scenario files: the SSP parameter
sets, the reference results and the per-vehicle SSP packages (``cosim build-fmu --reference``)."""

from __future__ import annotations

from pathlib import Path

from cosim.fmu.reference_results import shipped_vehicles, write_reference
from cosim.fmu.ssp import ensure_ssp, write_parameter_sets


def write_products(fmu_path: Path) -> list[Path]:
    written = write_parameter_sets()
    for vehicle in shipped_vehicles():
        written.append(write_reference(vehicle, fmu_path))
        written.append(ensure_ssp(vehicle, fmu_path))
    return written
