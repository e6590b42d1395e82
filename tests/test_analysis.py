"""`cosim report` / `cosim compare`: the statistics and spectra against known signals, then both commands on
real lockstep runs of the real master (quiet big room vs turbulent small room), and bad input."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from cosim.analysis.commands import compare_cmd, report_cmd
from cosim.analysis.spectra import amplitude_spectrum, cross_spectrum, cumulative_rms, dominant_frequency
from cosim.analysis.stats import (
    describe,
    error_signals,
    mann_whitney,
    overrun_summary,
    quat_to_euler_zyx,
    solve_time_stats,
    spread_test,
    wrap_angle,
)
from tests.master_helpers import run, scenario

FS = 250.0


# --- pure functions ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("n", [2000, 2001])
def test_sine_gives_its_frequency_and_amplitude(n: int) -> None:
    t = np.arange(n) / FS
    x = 0.3 + 0.02 * np.sin(2 * np.pi * 12.5 * t + 0.4)  # 12.5 Hz is a bin of a 2000-sample record
    f, amp = amplitude_spectrum(x, FS)
    hz, peak = dominant_frequency(f, amp)
    assert amp[0] == 0.0  # DC (the 0.3 offset) is ignored
    assert hz == pytest.approx(12.5, abs=FS / n)
    assert peak == pytest.approx(0.02, rel=1e-9 if n == 2000 else 0.01)


def test_off_bin_sine_and_a_slow_drift_do_not_hide_the_tone() -> None:
    t = np.arange(3000) / FS
    x = 0.05 * np.sin(2 * np.pi * 47.3 * t) + 0.001 * t
    hz, peak = dominant_frequency(*amplitude_spectrum(x, FS))
    assert abs(hz - 47.3) <= FS / 3000 and 0.6 * 0.05 < peak <= 0.05


@pytest.mark.parametrize("n", [1000, 1001])
def test_cumulative_rms_ends_at_the_std(n: int) -> None:
    x = np.random.default_rng(1).normal(2.0, 0.7, n)
    f, cum = cumulative_rms(x, FS)
    assert cum[-1] == pytest.approx(np.std(x), rel=1e-12)
    assert np.all(np.diff(cum) >= 0) and f[-1] <= FS / 2


def test_constant_offset_has_median_and_mean_offset_and_no_spread() -> None:
    s = describe(np.full(500, 0.042))
    assert s["median"] == pytest.approx(0.042) and s["mean"] == pytest.approx(0.042)
    assert s["iqr"] == 0.0 and s["range"] == 0.0


def _quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """q = qz(yaw) ⊗ qy(pitch) ⊗ qx(roll), Hamilton (qw, qx, qy, qz)."""
    def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        w1, x1, y1, z1 = a
        w2, x2, y2, z2 = b
        return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                         w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
    qx = np.array([math.cos(roll / 2), math.sin(roll / 2), 0, 0])
    qy = np.array([math.cos(pitch / 2), 0, math.sin(pitch / 2), 0])
    qz = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    return mul(qz, mul(qy, qx))


def _rot(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def test_euler_zyx_of_known_quaternions() -> None:
    q = _quat(0.1, -0.2, 0.3)
    assert np.allclose(quat_to_euler_zyx(*q), (0.1, -0.2, 0.3), atol=1e-12)
    assert np.allclose(quat_to_euler_zyx(1.0, 0.0, 0.0, 0.0), (0, 0, 0))
    # A 90° yaw about z as (cos 45°, 0, 0, sin 45°), and an unnormalised copy of it.
    assert np.allclose(quat_to_euler_zyx(*(2 * np.array([math.sqrt(0.5), 0, 0, math.sqrt(0.5)]))), (0, 0, math.pi / 2))
    # Random attitudes: Rz(ψ) Ry(θ) Rx(φ) of the returned angles is the quaternion's own rotation matrix.
    for q in np.random.default_rng(0).normal(size=(50, 4)):
        r, p, y = (float(v) for v in quat_to_euler_zyx(*q))
        cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
        rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        assert np.allclose(rz @ ry @ rx, _rot(q), atol=1e-9)


def test_yaw_error_wraps_across_pi() -> None:
    assert float(wrap_angle(np.array(3.1 - (-3.1)))) == pytest.approx(6.2 - 2 * math.pi)


def _ticks(n: int = 400, offset: tuple[float, float, float] = (0.01, -0.02, 0.03), yaw: float = 0.25,
           ref_yaw: float = 0.05) -> pd.DataFrame:
    q = _quat(0.0, 0.0, yaw)
    cols: dict[str, Any] = {"t": np.arange(n) / FS, "ref_yaw": np.full(n, ref_yaw)}
    for k, a in enumerate("xyz"):
        cols[f"ref_p{a}"] = np.full(n, 1.0 + k)
        cols[f"true_p{a}"] = cols[f"ref_p{a}"] + offset[k]
        cols[f"true_v{a}"] = np.zeros(n)
        cols[f"ref_v{a}"] = np.zeros(n)
        cols[f"true_w{a}"] = np.full(n, 0.1 * (k + 1))
    for k, a in enumerate("wxyz"):
        cols[f"true_q{a}"] = np.full(n, q[k])
    for i in range(1, 5):
        cols[f"f{i}"] = np.full(n, float(i))
        cols[f"pid__f{i}"] = np.zeros(n)  # a proposal column, not a rotor
    return pd.DataFrame(cols)


def test_error_signals_of_a_constant_offset() -> None:
    sig = error_signals(_ticks())
    for k, a in enumerate("xyz"):
        s = describe(sig["position_error"][a])
        assert s["median"] == pytest.approx((0.01, -0.02, 0.03)[k]) and s["iqr"] == pytest.approx(0, abs=1e-15)
        assert describe(sig["angular_velocity_error"][a])["mean"] == pytest.approx(0.1 * (k + 1))
    assert np.allclose(sig["orientation_error"]["z"], 0.2) and np.allclose(sig["orientation_error"]["x"], 0)
    assert list(sig["thrust"]) == ["f1", "f2", "f3", "f4"] and "actual_thrust" not in sig


def test_mann_whitney_detects_a_shift_and_not_an_identical_distribution() -> None:
    rng = np.random.default_rng(7)
    a, b = rng.normal(0, 1, 2000), rng.normal(0.3, 1, 2000)
    assert mann_whitney(a, b)["significant"] and mann_whitney(a, b)["p"] < 1e-6
    same = mann_whitney(a, a.copy())
    assert not same["significant"] and same["p"] == pytest.approx(1.0)
    assert not mann_whitney(a, rng.normal(0, 1, 2000))["significant"]
    # Zero-centred but three times wider: the location test passes it, the spread test does not.
    wide = rng.normal(0, 3, 2000)
    assert not mann_whitney(a, wide)["significant"] and spread_test(a, wide)["significant"]
    assert not spread_test(a, rng.normal(5, 1, 2000))["significant"]


def test_cross_spectrum_finds_a_shared_tone() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(5000) / FS
    tone = np.sin(2 * np.pi * 10 * t)
    c = cross_spectrum(tone + 0.1 * rng.normal(size=t.size), np.roll(tone, 3) + 0.1 * rng.normal(size=t.size), FS)
    assert c["peak_hz"] == pytest.approx(10, abs=0.5) and c["coherence_at_peak"] > 0.9
    noise = cross_spectrum(rng.normal(size=t.size), rng.normal(size=t.size), FS)
    assert noise["mean_coherence"] < 0.2


def test_solve_time_stats_and_overrun_summary() -> None:
    s = solve_time_stats(np.array([1.0, 2.0, 3.0, 4.0, 5.0, np.nan]), 3.5)
    assert s["n"] == 5 and s["p50"] == 3.0 and s["max"] == 5.0 and s["above_deadline_fraction"] == pytest.approx(0.4)
    causes = {"controller": 1, "delivery": 1, "unknown": 0, "invalid": 0, "no_command": 0}
    manifest = {"timing": {"a": {"overruns": 2, "missed_cycles": 3, "late": 1, "invalid": 0, "proposals": 10,
                                 "overrun_causes": causes}}}
    events: list[dict[str, Any]] = [
        {"event": "overrun"}, {"event": "overrun"}, {"event": "late_command", "missed_cycles": 3},
        {"event": "swap", "source": "event"}, {"event": "swap", "source": "failover"}, {"event": "controller_lost"}]
    o = overrun_summary(manifest, events)
    assert (o["overrun_events"], o["late_commands"], o["missed_cycles"], o["swaps"], o["failovers"],
            o["controller_lost"]) == (2, 1, 3, 2, 1, 1)
    assert o["per_controller"]["a"]["overrun_causes"] == causes
    from cosim.master.timing import format_causes

    assert format_causes(causes) == "controller 1, delivery 1" and format_causes(None) == "-"


# --- real runs ---------------------------------------------------------------------------------------------

SKIP = "0.5"


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A quiet hover (big room, sensor noise only) under 'pid' with a shadow 'stiff', and a turbulent hover 0.4 m
    from a small-room wall under 'nominal' (another name for the same baseline controller)."""
    tmp = tmp_path_factory.mktemp("analysis_runs")
    quiet = scenario([{"name": "pid", "module": "controllers.geometric", "active": True},
                      {"name": "stiff", "module": "controllers.geometric", "params": {"position_frequency": 4.5}}],
                     name="quiet", duration=2.5, environment="environments/big_room.toml",
                     effects={"noise": {"enabled": True}},
                     reference={"kind": "hover", "position": [0.0, 0.0, 1.5]})
    turbulent = scenario([{"name": "nominal", "module": "controllers.geometric", "active": True}],
                         name="turbulent", duration=2.5,
                         effects={"wall": {"enabled": True}, "ceiling": {"enabled": True},
                                  "turbulence": {"enabled": True}, "noise": {"enabled": True}},
                         reference={"kind": "hover", "position": [0.5, 0.0, 1.6]})
    out = {}
    for name, sc in (("quiet", quiet), ("turbulent", turbulent)):
        manifest, run_dir = run(sc, tmp / name)
        assert manifest["status"] == "completed"
        out[name] = run_dir
    return out


def _app() -> typer.Typer:
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.command("report")(report_cmd)
    app.command("compare")(compare_cmd)
    return app


def _invoke(*args: str) -> Any:
    return CliRunner().invoke(_app(), list(args))


def _numbers(x: Any) -> list[Any]:
    if isinstance(x, dict):
        return [v for item in x.values() for v in _numbers(item)]
    if isinstance(x, list):
        return [v for item in x for v in _numbers(item)]
    return [x] if x is None or (isinstance(x, int | float) and not isinstance(x, bool)) else []


def _check_figures(out: Path, rep: dict[str, Any]) -> None:
    md = (out / "report.md").read_text()
    for name in rep["figures"].values():
        png = out / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
        assert f"]({name})" in md


def test_report_on_one_run(runs: dict[str, Path]) -> None:
    result = _invoke("report", str(runs["quiet"]), "--skip", SKIP)
    assert result.exit_code == 0, result.output
    out = runs["quiet"] / "report"  # the default for one run
    rep = json.loads((out / "report.json").read_text())
    assert rep["kind"] == "report" and len(rep["runs"]) == 1
    r = rep["runs"][0]
    assert r["label"] == "pid" and r["sample_rate_hz"] == pytest.approx(250) and r["ticks_analysed"] == 500
    for section in ("stats", "spectra"):
        assert set(r[section]) == {"position_error", "orientation_error", "velocity_error",
                                   "angular_velocity_error", "thrust", "actual_thrust"}
        assert all(v is not None and math.isfinite(v) for v in _numbers(r[section]))
    assert set(r["stats"]["thrust"]) == {f"f{i}" for i in range(1, 7)}
    assert set(r["stats"]["position_error"]["x"]) >= {"median", "mean", "iqr", "range"}
    assert set(r["spectra"]["angular_velocity_error"]["x"]) == {"dominant_hz", "peak_amplitude"}
    st = r["solve_time"]
    assert set(st["controllers"]) == {"pid", "stiff"} and st["deadline_ms"] == pytest.approx(4.0)
    for s in (st["active"], *st["controllers"].values()):
        assert s["n"] == 625 and 0 < s["p50"] <= s["p90"] <= s["p99"] <= s["max"]
        assert 0 <= s["above_deadline_fraction"] <= 1
    assert {"overrun_events", "late_commands", "missed_cycles", "swaps", "failovers",
            "overrun_ticks"} <= set(r["overruns"])
    assert {"box_position_error", "box_thrust", "fft_position_error", "solve_ms"} <= set(rep["figures"])
    _check_figures(out, rep)
    md = (out / "report.md").read_text()
    assert "| Position error [m] | x |" in md and "Solve times" in md and "Overruns" in md
    assert "| run | controller | proposals | overruns | causes |" in md


def test_report_on_two_runs_labels_them_by_controller(runs: dict[str, Path], tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    result = _invoke("report", str(runs["quiet"]), str(runs["turbulent"]), "--skip", SKIP)
    assert result.exit_code == 0, result.output
    (out,) = (tmp_path / "reports").iterdir()  # reports/<timestamp>/ for several runs
    rep = json.loads((out / "report.json").read_text())
    assert [r["label"] for r in rep["runs"]] == ["pid", "nominal"]
    assert all(v is not None and math.isfinite(v) for r in rep["runs"] for v in _numbers(r["stats"]))
    _check_figures(out, rep)
    assert "median pid" in (out / "report.md").read_text()
    # The same controller twice is ambiguous: labelled by run id.
    result = _invoke("report", str(runs["turbulent"]), str(runs["turbulent"]), "--out", str(tmp_path / "same"))
    assert result.exit_code == 0, result.output
    labels = [r["label"] for r in json.loads((tmp_path / "same" / "report.json").read_text())["runs"]]
    assert len(set(labels)) == 2 and all(runs["turbulent"].name in lab for lab in labels)


def test_compare_quiet_and_turbulent(runs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    result = _invoke("compare", str(runs["quiet"]), str(runs["turbulent"]), "--out", str(out), "--skip", SKIP)
    assert result.exit_code == 0, result.output
    rep = json.loads((out / "report.json").read_text())
    assert rep["kind"] == "compare" and (rep["a"]["label"], rep["b"]["label"]) == ("quiet", "turbulent")
    _check_figures(out, rep)
    assert {"box_position_error", "fft_angular_velocity_error", "csd_errors", "csd_thrust"} <= set(rep["figures"])
    iqr = rep["normalisation_iqr_a"]["position_error"]
    assert all(v > 0 for v in iqr.values())
    # The turbulent small room spreads the errors (thesis ch. 3): larger IQR, and the tests see it.
    rate_a, rate_b = rep["a"]["stats"]["angular_velocity_error"], rep["b"]["stats"]["angular_velocity_error"]
    assert all(rate_b[a]["iqr"] > rate_a[a]["iqr"] for a in "xyz")
    rate = rep["mann_whitney"]["angular_velocity_error"]
    assert set(rate) == {"x", "y", "z"}
    assert all(set(t) >= {"U", "p", "significant", "spread"} and 0 <= t["p"] <= 1 for t in rate.values())
    assert any(t["significant"] or t["spread"]["significant"] for t in rate.values())
    assert all(t["spread"]["significant"] for t in rate.values())
    csd = rep["cross_spectra"]
    assert set(csd["position_error"]) == {"x–y", "x–z", "y–z"} and set(csd["angular_velocity_error"]) == {
        "x–y", "x–z", "y–z"}
    assert {"f1–f2", "f2–f3", "f6–f1"} <= set(csd["thrust"]) and len(csd["thrust"]) == 15
    for per in csd["thrust"].values():
        assert all(math.isfinite(v["peak_abs_pxy"]) and 0 <= v["coherence_at_peak"] <= 1 for v in per.values())
    md = (out / "report.md").read_text()
    assert "Mann–Whitney" in md and "| Angular velocity error | x |" in md


# --- bad input ---------------------------------------------------------------------------------------------

def _broken_copies(run_dir: Path, tmp: Path) -> dict[str, Path]:
    cases = {}
    empty = tmp / "empty"
    empty.mkdir()
    cases["empty"] = empty
    file = tmp / "file.txt"
    file.write_text("x")
    cases["file"] = file
    cases["missing"] = tmp / "no-such-run"
    no_ticks = tmp / "no_ticks"
    no_ticks.mkdir()
    shutil.copy(run_dir / "manifest.json", no_ticks)
    cases["no_ticks"] = no_ticks
    for name, damage in (("bad_manifest", "manifest.json"), ("bad_ticks", "ticks.parquet"),
                         ("bad_events", "events.jsonl")):
        d = tmp / name
        shutil.copytree(run_dir, d)
        (d / damage).write_text("{not json\n" * 3)
        cases[name] = d
    return cases


@pytest.mark.parametrize("case", ["empty", "file", "missing", "no_ticks", "bad_manifest", "bad_ticks",
                                  "bad_events", "skip_everything", "negative_skip"])
@pytest.mark.parametrize("command", ["report", "compare"])
def test_bad_input_exits_2_with_one_line(case: str, command: str, runs: dict[str, Path], tmp_path: Path) -> None:
    good = runs["quiet"]
    cases = _broken_copies(good, tmp_path)
    skip = {"skip_everything": "100", "negative_skip": "-1"}.get(case, SKIP)
    path = cases.get(case, good)
    args = [command, str(good), str(path)] if command == "compare" else [command, str(path)]
    result = _invoke(*args, "--out", str(tmp_path / "out"), "--skip", skip)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert "Traceback" not in result.output
    expect = "--skip" if case == "negative_skip" else str(path)
    assert expect in lines[0]
    assert not (tmp_path / "out" / "report.json").exists()
