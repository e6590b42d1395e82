"""The controller SDK (cosim.sdk): a controller named by module or by file path, in-process and as a process."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.config.errors import ConfigError
from cosim.config.vehicle import default_vehicle_path, load_vehicle
from cosim.sdk import Controller, Measurement
from cosim.sdk.loading import controller_class
from tests.master_helpers import run, scenario, ticks

#: A user's controller outside the repository: the README's example, holding the hover forces.
HOVER = '''
from cosim.sdk import Controller, Measurement, run_controller


class Hover(Controller):
    name = "hover"

    def __init__(self, vehicle, period, params):
        super().__init__(vehicle, period, params)
        self.forces = vehicle.hover_forces() * params.get("scale", 1.0)

    def step(self, m: Measurement):
        return self.forces


if __name__ == "__main__":
    raise SystemExit(run_controller(Hover))
'''


@pytest.fixture
def hover_file(tmp_path: Path) -> Path:
    path = tmp_path / "user" / "my_hover.py"
    path.parent.mkdir()
    path.write_text(HOVER)
    return path


def test_a_module_names_the_class_it_serves() -> None:
    cls = controller_class("controllers.geometric")
    assert issubclass(cls, Controller) and cls.__name__ == "GeometricProcess"
    assert controller_class("controllers.nmpc.controller:NMPCController") is controller_class("controllers.nmpc")


def test_a_file_names_its_controller_and_it_steps(hover_file: Path) -> None:
    vehicle = load_vehicle(default_vehicle_path())
    law = controller_class(str(hover_file))(vehicle, 0.004, {"scale": 1.0})
    z = np.zeros(3)
    m = Measurement(0, 0.0, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0, 0, 0]), z, z, z, z, z, 0.0, 0.004, True)
    np.testing.assert_allclose(law.step(m), vehicle.hover_forces())


@pytest.mark.parametrize(("target", "word"), [
    ("controllers.nope", "not found"), ("controllers.geometric:GeometricController", "not a cosim.sdk"),
    ("cosim.config.errors", "no run_controller"), ("missing/ctrl.py", "not found")])
def test_bad_targets_are_one_line_errors(target: str, word: str) -> None:
    with pytest.raises(ConfigError, match=word) as err:
        controller_class(target)
    assert "\n" not in str(err.value)


def test_a_scenario_flies_a_controller_named_by_file_path(hover_file: Path, tmp_path: Path) -> None:
    """The file lives outside the repository; the scenario names it relative to itself (here: absolute)."""
    ctrl = [{"name": "hover", "module": str(hover_file), "active": True}]
    manifest, run_dir = run(scenario(ctrl, duration=0.5, effects={}), tmp_path / "runs")
    assert manifest["status"] == "completed"
    df = ticks(run_dir)
    assert (df["active"] == "hover").all() and len(df) == 125
    hover = load_vehicle(default_vehicle_path()).hover_forces()
    np.testing.assert_allclose(df[[f"f{i + 1}" for i in range(len(hover))]].to_numpy()[5:], np.tile(hover, (120, 1)))


def test_a_missing_controller_file_is_a_scenario_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"controllers\[0\]\.module") as err:
        scenario([{"name": "hover", "module": "no/such/ctrl.py", "active": True}])
    assert "not found" in str(err.value)
