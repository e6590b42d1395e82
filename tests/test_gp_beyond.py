"""`make beyond`'s pipeline, short: collect under the nominal NMPC, train a small GP (real gpytorch), fly the
nominal NMPC and the GP-NMPC through the real master, controller processes and FMU in the small-room case."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from experiments.gp_beyond import errors, main, run_case, scenario_for
from experiments.gp_beyond_cases import CASES
from experiments.gp_beyond_summary import summary_markdown


def test_short_small_room_pipeline_gp_beats_nominal(tmp_path: Path) -> None:
    case = replace(next(c for c in CASES if c.name == "small_room"), controllers=("nmpc", "gp_nmpc"))
    # 30 s: the hyperparameters are fitted on samples 0.4 s apart; 20 s gives ~38, too few to learn the wall's
    # 0.07 m/s² pull against the turbulence on every noise realisation (ax held-out RMS 0.070 -> 0.087 on one)
    result = run_case(case, tmp_path / "runs", tmp_path / "gp", lambda _what, _frac: None, collect_duration=30.0,
                      eval_duration=5.0, inducing=20, iters=40, report=False)
    model = result["models"][0]
    assert (tmp_path / "gp" / "beyond_small_room.safetensors").is_file() and model["samples"] > 1500
    assert "ax" in model["used"], model  # the wall's pull toward +x is learned from the collection run
    nominal, gp = result["runs"]["nmpc"], result["runs"]["gp_nmpc"]
    # The nominal NMPC sits ~4-5 mm off toward the wall; the GP-NMPC must remove most of that offset.
    assert nominal["rms_mm"][0] > 3.0, nominal
    assert gp["rms_mm"][0] < 0.6 * nominal["rms_mm"][0], (gp, nominal)
    assert gp["rms3d_mm"] < nominal["rms3d_mm"]
    assert result["meets"]["gp_30pct_below_nominal"] == (gp["rms3d_mm"] <= 0.7 * nominal["rms3d_mm"])
    assert errors(Path(gp["run"]))["rms3d_mm"] == gp["rms3d_mm"]
    md = summary_markdown({"cases": {"small_room": result}, "runs_dir": str(tmp_path)})
    assert "| a | small_room | gp_nmpc |" in md


def test_bad_input_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no controller 'nope'"):
        scenario_for("beyond_small_room", "nope", "lockstep", None, tmp_path)
    with pytest.raises(SystemExit):
        main(["--cases", "no_such_case", "--runs-dir", str(tmp_path)])


def test_a_subset_rerun_keeps_the_other_cases_whose_runs_exist(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    import json

    from experiments.gp_beyond import _earlier_cases

    monkeypatch.setattr("benchmarks.common.RESULTS", tmp_path)
    runs = tmp_path / "runs"
    (runs / "wall_hover" / "nmpc").mkdir(parents=True)
    cases = {"wall_hover": {"runs": {"nmpc": {"run": str(runs / "wall_hover" / "nmpc")}}},
             "circle": {"runs": {"nmpc": {"run": str(runs / "circle" / "nmpc")}}},  # its log is gone
             "small_room": {"runs": {"nmpc": {"run": str(runs / "wall_hover" / "nmpc")}}}}
    (tmp_path / "gp_beyond.json").write_text(json.dumps({"runs_dir": str(runs), "cases": cases}))
    assert set(_earlier_cases(runs, {"small_room"})) == {"wall_hover"}
    assert _earlier_cases(tmp_path / "elsewhere", set()) == {}
