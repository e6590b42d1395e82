"""What a user sees on the command line: one error line per class of bad input (an unknown key with the
closest valid key, a bad value, a missing file), exit 2, nothing started; and a real run whose first line is
its run id and directory, whose tables are not cut when stdout is not a terminal, and which ends with the story
of the run (who flew when, the switch, the swap's bump, deadline misses)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"
VEHICLE = SCENARIOS / "vehicles" / "fiberthex.toml"


def _cosim(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess[str]:
    """The real entry point in a subprocess: stdout is a pipe, as in CI."""
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})


def _scenario(tmp_path: Path, source: str, edit: tuple[str, str]) -> Path:
    """A shipped scenario with one edit, its vehicle and environment paths made absolute."""
    text = (SCENARIOS / source).read_text()
    assert edit[0] in text, edit
    text = text.replace(edit[0], edit[1], 1)
    text = re.sub(r'^(vehicle|environment) = "([^"]+)"', lambda m: f'{m.group(1)} = "{SCENARIOS / m.group(2)}"',
                  text, flags=re.M)
    path = tmp_path / "x.toml"
    path.write_text(text)
    return path


def _one_error(result: subprocess.CompletedProcess[str]) -> str:
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and result.stdout == ""  # nothing started
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


UNKNOWN_KEYS = {  # scenario edit → (field, message after "<file>: <field>: ")
    "top level": (("duration = 12.0", "duraton = 12.0"), "duraton",
                  "unknown key `duraton` in the top level; did you mean `duration`?"),
    "timing": (("period = 0.004", "perod = 0.004"), "timing.perod",
               "unknown key `perod` in [timing]; did you mean `period`?"),
    "effect": (("wall = { enabled = true }", "wall = { enabeld = true }"), "effects.wall.enabeld",
               "unknown key `enabeld` in [effects.wall]; did you mean `enabled`?"),
    "event": (('controller = "do_nmpc"', 'controler = "do_nmpc"'), "events[1].controler",
              "unknown key `controler` in [events[1]]; did you mean `controller`?"),
}


@pytest.mark.parametrize("case", sorted(UNKNOWN_KEYS))
def test_unknown_scenario_key_names_the_closest_valid_key(case: str, tmp_path: Path) -> None:
    edit, field, message = UNKNOWN_KEYS[case]
    path = _scenario(tmp_path, "demo.toml", edit)
    assert _one_error(_cosim("run", str(path), "--out", str(tmp_path / "runs"))) == f"error: {path}: {field}: {message}"
    assert not (tmp_path / "runs").exists()  # nothing started, nothing written


def test_unknown_key_in_a_vehicle_file_and_one_with_nothing_close(tmp_path: Path) -> None:
    vehicle = tmp_path / "v.toml"
    vehicle.write_text(VEHICLE.read_text().replace("mass = ", "mas = ", 1))
    line = _one_error(_cosim("hover", "--vehicle", str(vehicle)))
    assert line.startswith(f"error: {vehicle}: mas: unknown key `mas` in the top level; did you mean `mass`?")
    path = _scenario(tmp_path, "demo.toml", ("[timing]\n", "[timing]\nzzzz = 1\n"))
    line = _one_error(_cosim("run", str(path)))
    assert line.startswith(f"error: {path}: timing.zzzz: unknown key `zzzz` in [timing] (valid keys: ")
    assert "period" in line and "deadline" in line


def test_bad_value_names_file_field_and_value(tmp_path: Path) -> None:
    path = _scenario(tmp_path, "demo.toml", ("period = 0.004", 'period = "fast"'))
    line = _one_error(_cosim("run", str(path)))
    assert line.startswith(f"error: {path}: timing.period: ") and "'fast'" in line


def test_missing_file(tmp_path: Path) -> None:
    assert _one_error(_cosim("run", str(tmp_path / "nope.toml"))) == f"error: {tmp_path / 'nope.toml'}: file not found"
    path = _scenario(tmp_path, "demo.toml", ('vehicle = "vehicles/fiberthex.toml"', 'vehicle = "vehicles/nope.toml"'))
    assert _one_error(_cosim("run", str(path))).endswith("nope.toml: file not found")


def test_a_run_prints_its_id_first_full_width_tables_and_its_story(tmp_path: Path) -> None:
    """pid_shadow (PID controllers start fast), lockstep, 8.4 s: the offsets at 4 s and the swap at 8 s."""
    result = _cosim("run", str(SCENARIOS / "pid_shadow.toml"), "--duration", "8.4", "--out", str(tmp_path),
                    "--run-id", "manners")
    assert result.returncode == 0, result.stderr
    lines = [ln for ln in result.stdout.splitlines() if ln.strip()]
    assert lines[0] == f"run manners → {tmp_path / 'manners'}/", lines[:3]
    assert not any("…" in ln for ln in lines), result.stdout  # stdout is a pipe: no column cut to 80
    assert any(re.search(r"│ pid\*\s+│ +\d+ │", ln) for ln in lines), result.stdout
    story = result.stdout[result.stdout.index("what happened"):]
    assert re.search(r"0\.00–4\.00 s +pid flew \(pid_stiff in shadow\): settled error x [+-]\d", story), story
    assert "4.00 s  force_offset on" in story
    bump = re.search(r"8\.00 s  swap pid → pid_stiff: largest rotor-force step (\d+\.\d+) N", story)
    assert bump is not None and float(bump.group(1)) > 0, story
    assert "8.00–8.40 s  pid_stiff flew (pid in shadow)" in story and "deadline 4 ms (lockstep)" in story


def test_a_controller_named_by_file_path(tmp_path: Path) -> None:
    """`module = "my_hover.py"` (relative to the scenario) runs that file as the controller process."""
    (tmp_path / "my_hover.py").write_text(
        "from controllers.geometric import GeometricProcess\nfrom cosim.sdk import run_controller\n\n\n"
        "class MyHover(GeometricProcess):\n    pass\n\n\nif __name__ == '__main__':\n"
        "    raise SystemExit(run_controller(MyHover))\n")
    path = _scenario(tmp_path, "pid_shadow.toml", ('module = "controllers.geometric"\nactive = true',
                                                   'module = "my_hover.py"\nactive = true'))
    result = _cosim("run", str(path), "--duration", "2", "--out", str(tmp_path / "runs"), "--run-id", "byfile")
    assert result.returncode == 0, result.stderr
    assert "pid flew (pid_stiff in shadow)" in result.stdout
    manifest = (tmp_path / "runs" / "byfile" / "manifest.json").read_text()
    assert str(tmp_path / "my_hover.py") in manifest
    (tmp_path / "my_hover.py").unlink()
    line = _one_error(_cosim("run", str(path)))
    assert line == f"error: {path}: controllers[0].module: controller file '{tmp_path / 'my_hover.py'}' not found"
