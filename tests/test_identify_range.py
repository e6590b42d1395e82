"""``cosim identify --from T0 --to T1``: the log is cropped to that time range before anything reads it.

Logs made by the real FMU under the geometric controller (benchmarks/identify_data.py, 40 s at 100 Hz). The crop
keeps exactly the samples in the range (result.json's settings say which); a range outside the log, empty, or
too short is one line naming the option, exit 2, nothing written; and the log in which a 0.25 kg payload is
picked up at 18 s, which identified whole warns that the residual left changes during the log, does not warn
from 19 s on (the part after the change is steady).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from benchmarks.identify_data import SPECS, Dataset, dataset_dir, make
from cosim.closure.commands import identify_cmd
from cosim.config.errors import ConfigError
from cosim.identify.logs import MIN_SAMPLES, crop, read_log

CHANGE = "changes during the log"


@pytest.fixture(scope="module")
def payload(fmu_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Dataset:
    return make("payload_step", fmu_path, dataset_dir(tmp_path_factory.getbasetemp()))


def _cli(ds: Dataset, out: Path, *args: str) -> tuple[int, str, str]:
    app = typer.Typer()  # the command line, as `cosim identify` (a second command keeps the sub-command form)
    app.command("identify")(identify_cmd)
    app.command("noop")(lambda: None)
    result = CliRunner().invoke(app, ["identify", str(ds.log), "--vehicle", str(ds.vehicle), "--env",
                                      str(ds.environment), "--no-gp", "--json", "--out", str(out), *args])
    return result.exit_code, result.stdout, result.stderr


def test_crop_keeps_the_samples_in_the_range(payload: Dataset) -> None:
    flight = read_log(payload.log)
    t = pd.read_parquet(payload.log)["t"].to_numpy()
    assert len(flight) == len(t) == 4000
    part = crop(flight, 10.0, 20.0)
    inside = (t >= 10.0) & (t <= 20.0)
    assert len(part) == int(inside.sum()) == 1001
    np.testing.assert_array_equal(part.t, t[inside])
    np.testing.assert_array_equal(part.f, flight.f[inside])
    assert part.v is not None and flight.v is not None and np.array_equal(part.v, flight.v[inside])
    assert len(crop(flight, 30.0, None)) == int((t >= 30.0).sum()) == 1000
    assert len(crop(flight, None, 5.0)) == int((t <= 5.0).sum()) == 501
    assert crop(flight) is flight


BAD = {  # options -> (option named, what the line says)
    "after the end": (["--from", "100"], "--from", "100 s is after the end of the log (the log runs 0.00-39.99 s)"),
    "before the start": (["--to", "-1"], "--to", "-1 s is before the start of the log"),
    "empty": (["--from", "20", "--to", "20"], "--to", "empty time range: --to 20 s is not after --from 20 s"),
    "too short": (["--from", "39.9"], "--from", f"10 samples in the time range (at least {MIN_SAMPLES} are needed"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_range_is_one_line_naming_the_option(case: str, payload: Dataset, tmp_path: Path) -> None:
    args, option, what = BAD[case]
    code, out, err = _cli(payload, tmp_path / "out", *args)
    lines = err.strip().splitlines()
    assert code == 2 and out == "" and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"error: {payload.log}: {option}: {what}"), lines[0]
    assert not (tmp_path / "out").exists()


def test_range_error_is_a_config_error(payload: Dataset) -> None:
    with pytest.raises(ConfigError, match="after the end of the log") as info:
        crop(read_log(payload.log), 45.0, 50.0)
    assert info.value.field == "--from"


def test_the_part_after_a_payload_pick_up_is_steady(payload: Dataset, tmp_path: Path) -> None:
    assert SPECS["payload_step"].external_from == 18.0
    results = {}
    for name, args in (("whole", []), ("after", ["--from", "19"])):
        code, out, err = _cli(payload, tmp_path / name, *args)
        assert code == 0, err
        results[name] = json.loads(out)
        assert json.loads((tmp_path / name / "result.json").read_text())["settings"]["time_range"] == \
            results[name]["settings"]["time_range"]
    whole, after = results["whole"]["settings"]["time_range"], results["after"]["settings"]["time_range"]
    assert whole == {"from_s": None, "to_s": None, "first_s": 0.0, "last_s": pytest.approx(39.99), "samples": 4000}
    assert after["from_s"] == 19.0 and after["to_s"] is None and after["samples"] == 2100
    assert after["first_s"] == pytest.approx(19.0) and after["last_s"] == pytest.approx(39.99)
    assert [w for w in results["whole"]["warnings"] if CHANGE in w], results["whole"]["warnings"]
    assert not [w for w in results["after"]["warnings"] if CHANGE in w], results["after"]["warnings"]
