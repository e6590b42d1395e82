"""Measure every figure of a budget file and judge it: what the CI tests and ``update_budgets`` share."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

from cosim.timing.budgets import BudgetFile, Check, ControllerBudget, check_ratio
from cosim.timing.instructions import CountSpec, Workload, count, plant_spec


def controller_workload(c: ControllerBudget, label: str | None = None, factory: str | None = None) -> Workload:
    return Workload(label or c.name, factory or c.factory, dict(c.params), c.scenario)


def count_all(budgets: BudgetFile, controllers: list[str] | None = None, plant: bool = True,
              extra: list[Workload] | None = None) -> dict[str, float]:
    """Instruction counts of the named controllers (default: all with an ``instructions_*`` figure), ``extra``
    workloads and the plant, in two callgrind children run side by side: ``{"nmpc.step": …, "plant_step": …}``."""
    names = controllers if controllers is not None else [
        n for n, c in budgets.controllers.items() if any(f.startswith("instructions") for f in c.figures)]
    workloads = [controller_workload(budgets.controllers[n]) for n in names] + list(extra or [])
    prepare(workloads)
    specs = []
    if workloads:
        specs.append(CountSpec("controllers", workloads))
    if plant and budgets.plant:
        specs.append(plant_spec())
    out: dict[str, float] = {}
    with ThreadPoolExecutor(max_workers=max(1, len(specs))) as pool:
        for result in pool.map(count, specs):
            out.update(result)
    return out


def prepare(workloads: list[Workload]) -> None:
    """Build the FMU and every controller once natively, so that whatever they compile and cache (the NMPC's
    generated C) is built here at full speed rather than inside the callgrind child."""
    from cosim.fmu.build import ensure_fmu
    from cosim.scenario.loading import load_scenario
    from cosim.sdk.loading import controller_class
    from cosim.timing.workload import resolve

    ensure_fmu()
    for w in workloads:
        sc = load_scenario(resolve(w.scenario))
        controller_class(w.factory)(sc.vehicle_model, sc.timing.period, dict(w.params))


def instruction_checks(c: ControllerBudget, counts: dict[str, float], label: str | None = None,
                       subject: str | None = None) -> list[Check]:
    """``c``'s instruction budgets against the counts of region ``label`` (default: the controller's own)."""
    label = label or c.name
    checks = []
    for figure, region in (("instructions_step", "step"), ("instructions_rti", "rti")):
        budget = c.figures.get(figure)
        if budget is not None:
            key = f"{label}.{region}"
            if key not in counts:
                raise KeyError(f"no instruction count {key!r} (has the controller an .rti?): got {sorted(counts)}")
            checks.append(check_ratio(budget, counts[key], subject or label))
    return checks


def plant_checks(budgets: BudgetFile, counts: dict[str, float]) -> list[Check]:
    b = budgets.plant.get("instructions_step")
    return [check_ratio(b, counts["plant_step"], "plant")] if b is not None else []
