"""The master's preflight checks the model files a controller class declares (``Controller.model_files``), not
parameters it guesses by name: a missing or malformed one is one line naming the scenario file and field."""

from __future__ import annotations

from pathlib import Path

import pytest

from cosim.config.errors import ConfigError
from cosim.master.preflight import preflight
from cosim.scenario.loading import load_scenario
from cosim.scenario.schema import Scenario
from tests.master_helpers import REPO

V, E = "scenarios/vehicles/fiberthex.toml", "scenarios/environments/big_room.toml"
MALFORMED = REPO / "tests" / "malformed" / "models"

#: A controller that keeps its model under a name preflight has never heard of, checked by its own hook.
OWN_CONTROLLER = '''
from pathlib import Path
from typing import Any

import numpy as np

from cosim.config.errors import ConfigError
from cosim.sdk import Controller, run_controller
from cosim.sdk.controller import ModelFileRef


def _check(path: Path, vehicle: Any) -> None:
    if path.read_text().strip() != "good":
        raise ConfigError("not a weights file", path=path)


class Weighted(Controller):
    @classmethod
    def model_files(cls, params: dict[str, Any]) -> list[ModelFileRef]:
        return [ModelFileRef("weights", Path(params["weights"]), _check)]

    def step(self, m: Any) -> np.ndarray:
        return np.zeros(self.vehicle.n_rotors)


if __name__ == "__main__":
    raise SystemExit(run_controller(Weighted))
'''


def _scenario(tmp_path: Path, module: str, params: str) -> tuple[Path, Scenario]:
    path = tmp_path / "s.toml"
    path.write_text(f'''name = "s"
seed = 1
duration = 1.0
vehicle = "{REPO}/{V}"
environment = "{REPO}/{E}"
[reference]
kind = "hover"
position = [0.0, 0.0, 1.0]
[[controllers]]
name = "c"
module = "{module}"
active = true
params = {{ {params} }}
''')
    return path, load_scenario(path)


def _error(tmp_path: Path, module: str, params: str) -> str:
    path, scenario = _scenario(tmp_path, module, params)
    with pytest.raises(ConfigError) as err:
        preflight(scenario, path, tmp_path / "out", None)
    line = str(err.value)
    assert "\n" not in line and str(path) in line, line
    return line


def test_missing_identified_model_file_names_the_field(tmp_path: Path) -> None:
    line = _error(tmp_path, "controllers.nmpc", f'model_file = "{tmp_path}/nope.toml"')
    assert "controllers[0].params.model_file" in line and "nope.toml not found" in line


@pytest.mark.parametrize("name", ["empty.toml", "wrong_format.toml", "not_toml.toml"])
def test_malformed_identified_model_file_names_file_and_field(name: str, tmp_path: Path) -> None:
    line = _error(tmp_path, "controllers.nmpc", f'model_file = "{MALFORMED / name}"')
    assert "controllers[0].params.model_file" in line and name in line


def test_a_declared_file_under_any_name_is_checked(tmp_path: Path) -> None:
    (tmp_path / "ctrl.py").write_text(OWN_CONTROLLER)
    weights = tmp_path / "w.txt"
    weights.write_text("bad")
    line = _error(tmp_path, f"{tmp_path}/ctrl.py", f'weights = "{weights}"')
    assert "controllers[0].params.weights" in line and "not a weights file" in line
    weights.write_text("good")
    path, scenario = _scenario(tmp_path, f"{tmp_path}/ctrl.py", f'weights = "{weights}"')
    preflight(scenario, path, tmp_path / "out", None)


def test_an_undeclared_parameter_is_not_a_model_file(tmp_path: Path) -> None:
    """``model`` means nothing to a controller that declares no model files (it was a hard-coded name)."""
    (tmp_path / "ctrl.py").write_text(OWN_CONTROLLER.replace(
        'return [ModelFileRef("weights", Path(params["weights"]), _check)]', "return []"))
    path, scenario = _scenario(tmp_path, f"{tmp_path}/ctrl.py", f'model = "{tmp_path}/nope.pt"')
    preflight(scenario, path, tmp_path / "out", None)
