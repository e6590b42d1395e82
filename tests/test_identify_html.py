"""``cosim identify``'s report.html on real identifications of logs made by our FMU (benchmarks/identify_data.py):

- ``warned``: the exponential ground effect (not the plant's law: a shape-free gain with a named law beside it)
  identified against a vehicle file declaring 1.7 kg for the 2.4 kg vehicle — a sanity warning, a mass error and
  effects that cancel, so the warnings are real;
- ``closed``: the plant's ground effect with ``--closed-loop`` (declared / identified / true model flown).

The page must carry the warnings first and the numbers of result.json, and in Debian's headless chromium load with
no console error and no network request and draw every figure with its data.
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
import typer
from typer.testing import CliRunner

from benchmarks.closed_loop import scenario_file
from benchmarks.identify_data import dataset_dir, make
from cosim.closure.commands import identify_cmd, run_closure
from cosim.identify.html_report import warnings_section
from cosim.identify.residual import AXES
from cosim.identify.tables import column_name
from tests.test_report_browser import DevTools, page  # noqa: F401  (page: the chromium fixture)


@pytest.fixture(scope="module")
def runs(fmu_path: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("identify_html")
    data = dataset_dir(tmp_path_factory.getbasetemp())
    exp = make("exp_ground", fmu_path, data)
    light = tmp / "light.toml"
    light.write_text(exp.vehicle.read_text().replace("mass = 2.4", "mass = 1.7"))
    assert "mass = 1.7" in light.read_text()
    app = typer.Typer()  # the command line, as `cosim identify` (a second command keeps the sub-command form)
    app.command("identify")(identify_cmd)
    app.command("noop")(lambda: None)
    # the command line's own defaults (they are the library's: min_explained 0.01 keeps the weaker ground effect)
    cli = CliRunner().invoke(app, ["identify", str(exp.log), "--vehicle", str(light), "--env", str(exp.environment),
                                   "--no-gp", "--out", str(tmp / "warned")])
    assert cli.exit_code == 0, cli.output
    assert f"report: {tmp / 'warned' / 'report.html'} (open in a browser" in " ".join(cli.output.split())
    ground = make("ground", fmu_path, data)
    closed = run_closure(ground.log, ground.vehicle, ground.environment, out_dir=tmp / "closed", gp=False,
                         closed_loop=scenario_file("ground", tmp / "scenario.toml"))
    assert closed.files["report_html"] == tmp / "closed" / "report.html" and closed.files["report_html"].exists()
    return {"warned": tmp / "warned", "closed": tmp / "closed"}


def _doc(out: Path) -> tuple[dict[str, Any], str]:
    return json.loads((out / "result.json").read_text()), (out / "report.html").read_text(encoding="utf-8")


def test_warnings_come_first_and_every_number_of_the_result_is_shown(runs: dict[str, Path]) -> None:
    doc, text = _doc(runs["warned"])
    assert any("declared weight" in w for w in doc["warnings"]), doc["warnings"]  # the sanity finding
    body = text[text.index("<body>"):]
    assert body.index("<section id='warnings' class='warnings'>") < body.index("<h2>Effects found")
    assert body.index("<h2>Effects found") < body.index("<h2>Evidence")
    for w in doc["warnings"]:
        assert html.escape(w) in body, w
    assert {e["key"] for e in doc["effects"]} == {"ground", "mass_error"}
    for e in doc["effects"]:
        for k, v in e["params"].items():
            assert f"{k} = {v:.4g} ± {e['uncertainty'][k]:.2g}" in body, (k, v)
        assert f"{100 * e['share']:.1f} %" in body and f"{e['drop_one_gain']:.3g}" in body
    law = next(e for e in doc["effects"] if e["key"] == "ground")["evidence"]["named_law"]
    assert f"{law['law']}: " in body and f"R² {law['r2']:.3f}" in body
    for a in AXES:
        before, after = doc["before"]["heldout_rmse"][a], doc["after"]["heldout_rmse"][a]
        assert f"<td>{before:.4g}</td><td>{after:.4g}</td><td>{100 * (1 - after / before):.1f} %</td>" in body


def test_closed_loop_table_and_no_warnings(runs: dict[str, Path]) -> None:
    doc, text = _doc(runs["closed"])
    assert doc["warnings"] == [] and "<section id='warnings' class='warnings none'><h2>No warnings" in text
    loop = doc["closed_loop"]
    for name in ("declared", "identified", "true"):
        t = loop[name]["tracking_mm"]
        cells = "".join(f"<td>{t[a]['median_mm']:.2f} / {t[a]['rms_mm']:.2f} / {t[a]['max_abs_mm']:.2f}</td>"
                        for a in "xyz")
        assert f"<tr><td>{name}</td>{cells}<td>completed</td>" in text, name
    assert f"<td>{100 * loop['rms_reduction']['z']:.1f} %</td>" in text


def test_residual_table_carries_each_effects_traced_variable(runs: dict[str, Path]) -> None:
    doc, _ = _doc(runs["warned"])
    schema = pq.read_schema(runs["warned"] / "residual.parquet")
    for e in doc["effects"]:
        meta = schema.field(f"{column_name(e['key'])}_trace").metadata
        assert meta[b"description"].decode() == e["evidence"]["traced"]
        assert meta[b"axis"].decode() == "fz"  # both act along body z
    assert schema.field("ground_trace").metadata[b"unit"] == b"m"


def test_text_from_data_is_escaped() -> None:
    out = warnings_section({"warnings": ["<script>alert(1)</script> & co"]}, None)
    assert "<script>" not in out and "&lt;script&gt;alert(1)&lt;/script&gt; &amp; co" in out


FIGURES_JS = """JSON.stringify({first: document.body.children[1].id, warnings: document.querySelectorAll(
  '#warnings li').length, figures: Array.from(document.querySelectorAll('.js-plotly-plot')).map(d => ({
  id: d.id, svg: d.querySelectorAll('svg.main-svg').length, traces: d.querySelectorAll('g.trace').length,
  points: d.querySelectorAll('g.trace path.point').length, lines: d.querySelectorAll('g.trace path.js-line').length,
  xaxes: d._fullLayout ? Object.keys(d._fullLayout).filter(k => /^xaxis\\d*$/.test(k)).length : 0,
  data: d._fullData.map(t => t._length)}))})"""


@pytest.mark.parametrize("name", ["warned", "closed"])
def test_page_loads_clean_and_draws_every_figure(name: str, runs: dict[str, Path], page: DevTools) -> None:  # noqa: F811
    doc, _ = _doc(runs[name])
    page.load(runs[name] / "report.html")
    found = page.evaluate(FIGURES_JS)
    assert page.errors() == []
    requests = page.requests()
    assert requests and all(u.startswith(("file:", "data:")) for u in requests), requests
    assert found["first"] == "warnings" and found["warnings"] == len(doc["warnings"])  # right after the title
    figures = {f["id"]: f for f in found["figures"]}
    assert list(figures) == [f"fig-evidence-{k}" for k in range(len(doc["effects"]))] + ["fig-time"]
    for f in figures.values():
        assert f["svg"] >= 1 and f["traces"] == len(f["data"]) and all(n > 0 for n in f["data"]), f
    for k, e in enumerate(doc["effects"]):
        f = figures[f"fig-evidence-{k}"]
        shape = e["evidence"]["form"].startswith("monotone spline")
        assert f["xaxes"] == (2 if shape else 1), f  # a shape-free law: its gain and named law beside
        assert f["points"] >= 1000 and f["lines"] >= (5 if shape else 3), f  # samples drawn; fit, law, means
    assert figures["fig-time"]["lines"] == 2 * len(AXES) and figures["fig-time"]["xaxes"] == len(AXES)
