"""The timing budget file (``tests/timing_budgets.toml``), the checks against it, and their failure messages.

A *figure* is one number a check measures (instructions per step, a wall-time ratio, a realtime overrun rate);
its *budget* is a committed baseline and an allowed ratio (``measured / baseline ≤ max_ratio``) or an absolute
limit. Every failed check says which controller (or subject), which figure, the measured value, the budget and
by how much it is over, and how to re-measure the baseline when the change was intended. The file's tables
(``[controllers.<name>]`` with ``instructions_step``, ``instructions_rti``, ``wall_step_ratio``;
``[plant.instructions_step]``; ``[realtime.<name>]``) are laid out in docs/timing.md; the file itself is
commented.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.config.loading import repo_root

DEFAULT_PATH = repo_root() / "tests" / "timing_budgets.toml"
UPDATE_COMMAND = ".venv/bin/python -m cosim.timing.update_budgets"
CONTROLLER_FIGURES = {
    "instructions_step": "instructions per step",
    "instructions_rti": "instructions per RTI call",
    "wall_step_ratio": "× calibration",
}
PLANT_FIGURES = {"instructions_step": "instructions per step"}
REALTIME_FIGURES = {"p50_solve_ms": "ms", "p99_solve_ms": "ms"}
_NAME = re.compile(r"^[A-Za-z0-9_]+$")


class BudgetError(ValueError):
    """The budget file is malformed; the message names the file and the table."""


class TimingRegressionError(AssertionError):
    """A timing check failed. ``checks`` are the failed :class:`Check` objects; the message describes each."""

    def __init__(self, message: str, checks: list[Check]) -> None:
        super().__init__(message)
        self.checks = checks


@dataclass(frozen=True)
class Budget:
    """One figure's budget: ``measured / baseline ≤ max_ratio``."""

    section: str  # the TOML table, e.g. "controllers.nmpc.instructions_step"
    subject: str  # the controller (or "plant", or the realtime run's controller)
    figure: str  # e.g. "instructions_step"
    unit: str
    baseline: float | None
    max_ratio: float
    how: str = ""
    options: dict[str, Any] = field(default_factory=dict)  # any further keys of the table


@dataclass(frozen=True)
class ControllerBudget:
    name: str
    factory: str
    params: dict[str, Any]
    scenario: str
    figures: dict[str, Budget]


#: Absolute limits of a realtime run: figure → its unit (``max_<figure>`` and ``max_<figure>_contended`` keys).
REALTIME_LIMITS = {"overrun_rate": "%", "solve_over_deadline_rate": "%", "p50_deadline_fraction": "× deadline",
                   "p99_deadline_fraction": "× deadline"}


@dataclass(frozen=True)
class RealtimeBudget:
    """A short realtime run and its limits.

    ``limits[figure] = (quiet, contended)``: the quiet limit holds when the CPU was quiet during the run
    (system-wide CPU pressure, ``/proc/pressure/cpu`` "some", at most ``contended_pressure``), the contended
    one otherwise, so a busy shared runner does not fail the build while a gross regression still does. A
    limit of ``inf`` means the figure is reported but not judged (in that state).
    ``figures`` are ratio budgets like any other (``p99_solve_ms``).
    """

    name: str
    scenario: str
    duration: float
    controller: str
    contended_pressure: float
    limits: dict[str, tuple[float, float]]
    figures: dict[str, Budget]
    attempts: int = 2


@dataclass(frozen=True)
class BudgetFile:
    path: Path
    calibration_version: int
    controllers: dict[str, ControllerBudget]
    plant: dict[str, Budget]
    realtime: dict[str, RealtimeBudget]

    def all_budgets(self) -> list[Budget]:
        out = [b for c in self.controllers.values() for b in c.figures.values()]
        out += list(self.plant.values())
        out += [b for r in self.realtime.values() for b in r.figures.values()]
        return out


def _num(table: dict[str, Any], key: str, where: str, default: float | None = None, inf_ok: bool = False) -> float:
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value) or (
            math.isinf(value) and not (inf_ok and value > 0)):
        raise BudgetError(f"{where}.{key}: must be a finite number{' or inf' if inf_ok else ''} (got {value!r})")
    return float(value)


def _budget(table: Any, section: str, subject: str, figure: str, unit: str, path: Path) -> Budget:
    where = f"{path}: [{section}]"
    if not isinstance(table, dict):
        raise BudgetError(f"{where}: must be a table")
    baseline = table.get("baseline")
    if baseline is not None:
        baseline = _num(table, "baseline", where)
        if baseline <= 0:
            raise BudgetError(f"{where}.baseline: must be > 0 (got {baseline})")
    max_ratio = _num(table, "max_ratio", where, 1.25)
    if max_ratio < 1.0:
        raise BudgetError(f"{where}.max_ratio: must be ≥ 1 (got {max_ratio})")
    options = {k: v for k, v in table.items() if k not in ("baseline", "max_ratio", "how")}
    return Budget(section, subject, figure, unit, baseline, max_ratio, str(table.get("how", "")), options)


def _figures(table: dict[str, Any], known: dict[str, str], prefix: str, subject: str, path: Path,
             allowed_keys: set[str]) -> dict[str, Budget]:
    out = {}
    for key, value in table.items():
        if key in known:
            out[key] = _budget(value, f"{prefix}.{key}", subject, key, known[key], path)
        elif key not in allowed_keys:
            raise BudgetError(f"{path}: [{prefix}]: unknown key {key!r} (figures: {', '.join(known)})")
    return out


def load_budgets(path: str | Path = DEFAULT_PATH) -> BudgetFile:
    """Parse and check the budget file."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise BudgetError(f"{p}: {exc}") from None
    controllers: dict[str, ControllerBudget] = {}
    for name, table in data.get("controllers", {}).items():
        where = f"{p}: [controllers.{name}]"
        if not _NAME.match(name) or not isinstance(table, dict):
            raise BudgetError(f"{where}: a controller budget is a table named with letters, digits and _")
        if not isinstance(table.get("factory"), str):
            raise BudgetError(f"{where}.factory: required, 'package.module:ClassName'")
        params = table.get("params", {})
        if not isinstance(params, dict):
            raise BudgetError(f"{where}.params: must be a table")
        figures = _figures(table, CONTROLLER_FIGURES, f"controllers.{name}", name, p, {"factory", "params",
                                                                                       "scenario"})
        controllers[name] = ControllerBudget(name, table["factory"], params,
                                             str(table.get("scenario", "scenarios/thesis_nmpc.toml")), figures)
    plant = _figures(data.get("plant", {}), PLANT_FIGURES, "plant", "plant", p, set())
    realtime: dict[str, RealtimeBudget] = {}
    for name, table in data.get("realtime", {}).items():
        where = f"{p}: [realtime.{name}]"
        if not _NAME.match(name) or not isinstance(table, dict):
            raise BudgetError(f"{where}: a realtime budget is a table named with letters, digits and _")
        for key in ("scenario", "controller"):
            if not isinstance(table.get(key), str):
                raise BudgetError(f"{where}.{key}: required (a string)")
        keys = {"scenario", "controller", "duration", "contended_pressure", "attempts"}
        limits = {}
        for figure in REALTIME_LIMITS:
            quiet = _num(table, f"max_{figure}", where, math.inf, inf_ok=True)
            limits[figure] = (quiet, _num(table, f"max_{figure}_contended", where, quiet, inf_ok=True))
            keys |= {f"max_{figure}", f"max_{figure}_contended"}
        figures = _figures(table, REALTIME_FIGURES, f"realtime.{name}", table["controller"], p, keys)
        realtime[name] = RealtimeBudget(name, table["scenario"], _num(table, "duration", where, 6.0),
                                        table["controller"], _num(table, "contended_pressure", where, 0.2), limits,
                                        figures, int(_num(table, "attempts", where, 2)))
    return BudgetFile(p, int(data.get("calibration_version", 0)), controllers, plant, realtime)


# --- checks ----------------------------------------------------------------------------------------------------
def _fmt(value: float, unit: str) -> str:
    if unit.startswith("instructions"):
        return f"{value:,.0f} {unit}"
    if unit.startswith("×"):
        return f"{value:.3f}{unit}"
    if unit == "ms":
        return f"{value:.3f} ms"
    if unit == "%":
        return f"{value:.2f} %"
    return f"{value:.4g} {unit}".rstrip()


@dataclass(frozen=True)
class Check:
    """One figure measured and judged. ``limit`` is the largest value that passes."""

    subject: str
    figure: str
    unit: str
    measured: float
    limit: float
    passed: bool
    baseline: float | None = None
    max_ratio: float | None = None
    section: str = ""
    how: str = ""
    note: str = ""

    @property
    def ratio(self) -> float | None:
        return self.measured / self.baseline if self.baseline else None

    def summary(self) -> str:
        """One line: subject, figure, measured value, budget, verdict."""
        if self.baseline is not None and self.max_ratio is not None:
            r = self.measured / self.baseline
            budget = f"{r:.2f}× baseline {_fmt(self.baseline, self.unit)} (allowed ≤ {self.max_ratio:.2f}×)"
        elif math.isinf(self.limit):
            budget = "not judged"
        else:
            budget = f"limit {_fmt(self.limit, self.unit)}"
        verdict = "ok" if self.passed else "OVER"
        note = f"; {self.note}" if self.note else ""
        return f"{verdict:4} {self.subject} {self.figure}: {_fmt(self.measured, self.unit)}, {budget}{note}"

    def failure(self) -> str:
        """The failure message: which controller, which figure, by how much, and what to do."""
        where = f" (budget: {self.section})" if self.section else ""
        if self.baseline is not None and self.max_ratio is not None:
            r = self.measured / self.baseline
            text = (f"timing regression in controller '{self.subject}': figure '{self.figure}' is "
                    f"{_fmt(self.measured, self.unit)}, {r:.2f}× the baseline {_fmt(self.baseline, self.unit)} "
                    f"({(r - 1) * 100:+.1f} %); allowed ≤ {self.max_ratio:.2f}×, so "
                    f"{(r / self.max_ratio - 1) * 100:.1f} % over the tolerance{where}.")
        else:
            over = self.measured / self.limit if self.limit > 0 else math.inf
            text = (f"timing regression in controller '{self.subject}': figure '{self.figure}' is "
                    f"{_fmt(self.measured, self.unit)}, over its limit {_fmt(self.limit, self.unit)} by "
                    f"{(over - 1) * 100:.1f} % ({over:.2f}× the limit){where}.")
        if self.note:
            text += f" {self.note}."
        if self.how:
            text += f" Measured: {self.how}."
        return text


def check_ratio(budget: Budget, measured: float, subject: str | None = None, note: str = "") -> Check:
    """``measured`` against ``budget``; ``subject`` names what was measured if not the budget's own controller
    (e.g. a modified controller checked against the original's budget)."""
    if budget.baseline is None:
        raise BudgetError(f"[{budget.section}] has no baseline yet: measure it with {UPDATE_COMMAND}")
    limit = budget.baseline * budget.max_ratio
    return Check(subject or budget.subject, budget.figure, budget.unit, measured, limit, measured <= limit,
                 budget.baseline, budget.max_ratio, budget.section, budget.how, note)


def check_limit(subject: str, figure: str, unit: str, measured: float, limit: float, section: str = "",
                how: str = "", note: str = "") -> Check:
    """``measured ≤ limit`` (an absolute limit, e.g. an overrun rate)."""
    return Check(subject, figure, unit, measured, limit, measured <= limit, section=section, how=how, note=note)


def assert_checks(checks: list[Check]) -> None:
    """Raise :class:`TimingRegressionError` describing every failed check (all of them, not just the first)."""
    failed = [c for c in checks if not c.passed]
    if failed:
        lines = [c.failure() for c in failed]
        lines.append(f"If the change is intended, re-measure the baselines: {UPDATE_COMMAND} (docs/timing.md).")
        raise TimingRegressionError("\n".join(lines), failed)


# --- rewriting baselines in place (comments and layout kept) ---------------------------------------------------
_HEADER = re.compile(r"^\s*\[([^\[\]]+)\]\s*(#.*)?$")
_BASELINE = re.compile(r"^(\s*baseline\s*=\s*)([^#\n]*?)(\s*#.*)?$")


def format_baseline(value: float, unit: str) -> str:
    if unit.startswith("instructions"):
        return str(round(value))
    return f"{value:.4g}" if abs(value) < 1e4 else str(round(value))


def rewrite_baselines(text: str, values: dict[str, str]) -> str:
    """Set ``baseline = <value>`` in each named table (``{"controllers.nmpc.instructions_step": "123"}``),
    replacing the existing line (its comment kept) or adding one right after the table header."""
    lines = text.splitlines(keepends=True)
    out: list[str] = []
    current: str | None = None
    done: set[str] = set()

    def close_table() -> None:
        if current in values and current not in done:
            # No baseline line in the table: add one after its header.
            for j in range(len(out) - 1, -1, -1):
                m = _HEADER.match(out[j])
                if m and m.group(1).strip() == current:
                    out.insert(j + 1, f"baseline = {values[current]}\n")
                    break
            done.add(current)

    for line in lines:
        header = _HEADER.match(line)
        if header:
            close_table()
            current = header.group(1).strip()
            out.append(line)
            continue
        m = _BASELINE.match(line.rstrip("\n"))
        if m and current in values and current not in done:
            out.append(f"{m.group(1)}{values[current]}{m.group(3) or ''}\n")
            done.add(current)
            continue
        out.append(line)
    close_table()
    missing = set(values) - done
    if missing:
        raise BudgetError(f"no table(s) {sorted(missing)} in the budget file")
    return "".join(out)
