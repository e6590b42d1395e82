"""cosim hover: the quick-start hover flown by the one closed loop, with its options and console summary."""

from __future__ import annotations

import re

from typer.testing import CliRunner

from cosim.cli import app


def test_hover_cli_flies_the_point_with_the_chosen_effects_and_prints_its_summary() -> None:
    result = CliRunner().invoke(app, ["hover", "--duration", "1.0", "--position", "0.5,0.0,0.6",
                                      "--effect", "ground", "--seed", "4"])
    assert result.exit_code == 0, result.output
    out = result.output
    assert out.splitlines()[0].endswith("effects: ground")
    assert re.search(r"duration\s+1\.00 s, 250 ticks", out)
    final = re.search(r"final position\s+([-+.\d]+) ([-+.\d]+) ([-+.\d]+) m", out)
    assert final is not None
    assert abs(float(final[1]) - 0.5) < 0.05 and abs(float(final[3]) - 0.6) < 0.05  # it held the point
    ground = re.search(r"effect ground\s+\|F\| median ([.\d]+) N", out)
    assert ground is not None and float(ground[1]) > 0.1  # 0.6 m above the floor: ground effect acts
    assert "effect wall" not in out and "master tick" in out
    for axis in "xyz":
        e = re.search(rf"position error {axis} \(2nd half\)\s+median ([-+.\d]+) mm", out)
        assert e is not None and abs(float(e[1])) < 60.0


def test_hover_cli_refuses_a_point_outside_the_room_in_one_line() -> None:
    result = CliRunner().invoke(app, ["hover", "--position", "50,0,1", "--duration", "0.2"])
    assert result.exit_code == 2
    assert "Traceback" not in result.output and "error" in result.output
