"""Re-measure the baselines of the timing budget file and rewrite its ``baseline = …`` lines in place.

    .venv/bin/python -m cosim.timing.update_budgets                      # every figure
    .venv/bin/python -m cosim.timing.update_budgets --only nmpc          # one controller (all its figures)
    .venv/bin/python -m cosim.timing.update_budgets --only plant --only realtime.thesis_nmpc
    .venv/bin/python -m cosim.timing.update_budgets --dry-run            # measure and print, write nothing

Instruction counts are measured once (they are deterministic); wall ratios ``--wall-runs`` times (median);
realtime median and p99 solve times ``--realtime-runs`` times (median), from the runs on a quiet CPU only (a
run on a contended CPU is printed and ignored unless ``--accept-contended``). Run it on a quiet machine, then
review the diff and commit it.
Tolerances (``max_ratio``, limits) are never changed: edit them by hand.
"""

from __future__ import annotations

import argparse
import re
import statistics
import sys
from pathlib import Path

from cosim.timing.budgets import DEFAULT_PATH, Budget, BudgetFile, format_baseline, load_budgets, rewrite_baselines
from cosim.timing.calibration import VERSION as CALIBRATION_VERSION
from cosim.timing.instructions import unavailable_reason


def _selected(budgets: BudgetFile, only: list[str]) -> tuple[list[str], bool, list[str]]:
    """(controllers, plant?, realtime runs) named by ``--only`` (everything when empty)."""
    if not only:
        return list(budgets.controllers), bool(budgets.plant), list(budgets.realtime)
    controllers, plant, realtime = [], False, []
    for name in only:
        if name == "plant":
            plant = True
        elif name == "realtime":
            realtime += list(budgets.realtime)
        elif name.startswith("realtime."):
            if name[9:] not in budgets.realtime:
                raise SystemExit(f"error: no [realtime.{name[9:]}] in {budgets.path}")
            realtime.append(name[9:])
        elif name in budgets.controllers:
            controllers.append(name)
        else:
            raise SystemExit(f"error: --only {name!r}: not a controller of {budgets.path} "
                             f"({', '.join(budgets.controllers)}), 'plant', 'realtime' or 'realtime.NAME'")
    return controllers, plant, realtime


def measure(budgets: BudgetFile, only: list[str], wall_runs: int = 5, realtime_runs: int = 3,
            log: bool = True, accept_contended: bool = False) -> dict[str, float]:
    """New baselines by table name (``{"controllers.nmpc.instructions_step": 1.09e7, …}``)."""
    from cosim.timing import realtime, suite, wall

    def say(text: str) -> None:
        if log:
            print(text, flush=True)

    controllers, plant, runs = _selected(budgets, only)
    new: dict[str, float] = {}
    counted = [n for n in controllers if any(f.startswith("instructions") for f in budgets.controllers[n].figures)]
    if counted or (plant and budgets.plant):
        reason = unavailable_reason()
        if reason:
            raise SystemExit(f"error: cannot measure instruction counts here: {reason}")
        say(f"counting instructions (callgrind): {', '.join(counted + (['plant'] if plant else []))} …")
        counts = suite.count_all(budgets, counted, plant)
        for n in counted:
            for figure, region in (("instructions_step", "step"), ("instructions_rti", "rti")):
                if figure in budgets.controllers[n].figures:
                    new[f"controllers.{n}.{figure}"] = counts[f"{n}.{region}"]
        if plant and "instructions_step" in budgets.plant:
            new["plant.instructions_step"] = counts["plant_step"]
    for n in controllers:
        c = budgets.controllers[n]
        b = c.figures.get("wall_step_ratio")
        if b is not None:
            samples = int(b.options.get("samples", 300))
            ratios = []
            for i in range(wall_runs):
                s = wall.measure(c.factory, c.scenario, c.params, samples)
                ratios.append(s.ratio)
                say(f"{n} wall_step_ratio run {i + 1}/{wall_runs}: {s.describe()}")
            new[b.section] = statistics.median(ratios)
    for name in runs:
        rt = budgets.realtime[name]
        values: dict[str, list[float]] = {"p50_solve_ms": [], "p99_solve_ms": []}
        for i in range(realtime_runs):
            r = realtime.run_realtime(rt.scenario, rt.controller, rt.duration)
            contended = realtime.is_contended(rt, r)
            if not contended or accept_contended:
                values["p50_solve_ms"].append(r.p50_solve_ms)
                values["p99_solve_ms"].append(r.p99_solve_ms)
            say(f"realtime.{name} run {i + 1}/{realtime_runs}: {r.describe()}"
                + ("  (CPU contended: not used for the baseline)" if contended and not accept_contended else ""))
        for figure, xs in values.items():
            b = rt.figures.get(figure)
            if b is None:
                continue
            if xs:
                new[b.section] = statistics.median(xs)
            else:
                say(f"realtime.{name}: every run was contended; [{b.section}] keeps its baseline "
                    "(re-run on a quiet machine, or pass --accept-contended)")
    return new


def _budget_by_section(budgets: BudgetFile) -> dict[str, Budget]:
    return {b.section: b for b in budgets.all_budgets()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cosim.timing.update_budgets",
                                     description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--file", type=Path, default=DEFAULT_PATH, help="budget file (default: %(default)s)")
    parser.add_argument("--only", action="append", default=[], metavar="SUBJECT",
                        help="a controller name, 'plant', 'realtime' or 'realtime.NAME' (repeatable)")
    parser.add_argument("--wall-runs", type=int, default=5, help="wall-ratio measurements (median)")
    parser.add_argument("--realtime-runs", type=int, default=3, help="realtime runs (median p99)")
    parser.add_argument("--accept-contended", action="store_true",
                        help="use realtime runs on a contended CPU for the baselines too")
    parser.add_argument("--dry-run", action="store_true", help="measure and print, do not write")
    args = parser.parse_args(argv)
    budgets = load_budgets(args.file)
    new = measure(budgets, args.only, args.wall_runs, args.realtime_runs, accept_contended=args.accept_contended)
    by_section = _budget_by_section(budgets)
    print(f"\n{'figure':45} {'old':>14} {'new':>14} {'new/old':>8}")
    values = {}
    for section, value in new.items():
        b = by_section[section]
        old = b.baseline
        ratio = f"{value / old:8.3f}" if old else "       -"
        print(f"{section:45} {format_baseline(old, b.unit) if old else '-':>14} "
              f"{format_baseline(value, b.unit):>14} {ratio}")
        values[section] = format_baseline(value, b.unit)
    if args.dry_run:
        print("dry run: nothing written")
        return 0
    text = rewrite_baselines(args.file.read_text(), values)
    walls = {f"controllers.{n}.wall_step_ratio" for n, c in budgets.controllers.items()
             if "wall_step_ratio" in c.figures}
    if walls and walls <= set(new):  # every wall ratio re-measured against the current calibration
        text = re.sub(r"^(calibration_version\s*=\s*)\d+", rf"\g<1>{CALIBRATION_VERSION}", text, count=1,
                      flags=re.MULTILINE)
    args.file.write_text(text)
    print(f"wrote {args.file} ({len(values)} baselines); review with: git diff {args.file}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
