"""No data file executes code: crafted GP model files are refused unread, each with one line naming the file.

The crafted files are written here by hand (pickle, raw bytes, the safetensors library), not by the code under
test; the pickle is shown to be live (unpickled elsewhere it does create its marker), so the test cannot pass
because the payload was inert.
"""

from __future__ import annotations

import json
import pickle
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.numpy import save_file

from cosim.config.errors import ConfigError
from cosim.gp.model_file import load_gp

REPO = Path(__file__).resolve().parents[1]


class _Payload:
    """Unpickling this calls ``open(marker, "w")``: creates the marker file."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str, str]]:
        return open, (str(self.marker), "w")


def _pickle_file(path: Path, marker: Path) -> Path:
    path.write_bytes(pickle.dumps({"header": {"format": "cosim-gp/1"}, "x": _Payload(marker)}))
    return path


def _torch_file(path: Path, marker: Path) -> Path:
    torch.save({"header": {"format": "cosim-gp/1"}, "x": _Payload(marker)}, path)  # zip + pickle, as cosim-gp/1
    return path


def _raw_safetensors(path: Path, header: bytes, body: bytes = b"") -> Path:
    path.write_bytes(struct.pack("<Q", len(header)) + header + body)
    return path


def test_the_crafted_pickle_is_live(tmp_path: Path) -> None:
    marker = tmp_path / "proof"
    pickle.loads(_pickle_file(tmp_path / "p.bin", marker).read_bytes())
    assert marker.exists()


@pytest.mark.parametrize("make", [_pickle_file, _torch_file], ids=["pickle", "torch_save"])
def test_a_pickle_renamed_to_a_model_file_runs_nothing(make: object, tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    path = make(tmp_path / "model.safetensors", marker)  # type: ignore[operator]
    with pytest.raises(ConfigError) as err:
        load_gp(path)
    assert not marker.exists()
    text = str(err.value)
    assert "\n" not in text and str(path) in text and "old GP model file" in text and "cosim train-gp" in text


def _valid_tensors(d: int = 3, m: int = 4) -> dict[str, np.ndarray]:
    return {"x_mean": np.zeros(d), "x_std": np.ones(d), "y_std": np.ones(1), "out0.Z": np.zeros((m, d)),
            "out0.alpha": np.zeros(m), "out0.lengthscale": np.ones(d), "out0.var_matrix": np.eye(m)}


def _header(**change: object) -> str:
    header: dict[str, object] = {"format": "cosim-gp", "schema": 2, "features": ["px", "py", "pz"],
                                 "targets": ["az"], "nominal_model_hash": "x",
                                 "outputs": [{"name": "az", "outputscale": 1.0, "noise": 0.1, "mean": 0.0,
                                              "used": True}]}
    header.update(change)
    return json.dumps(header)


def _malicious(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """name -> (file, a word its error must contain)."""
    p = tmp_path
    bad_offsets = json.dumps({"w": {"dtype": "F64", "shape": [1000000], "data_offsets": [0, 8000000]}}).encode()
    overlap = json.dumps({"a": {"dtype": "F64", "shape": [2], "data_offsets": [0, 16]},
                          "b": {"dtype": "F64", "shape": [2], "data_offsets": [8, 24]}}).encode()
    cases = {
        "huge_header_length": (p / "a.safetensors", "safetensors"),
        "header_not_json": (_raw_safetensors(p / "b.safetensors", b"\x00\xff{{not json" + b" " * 6), "safetensors"),
        "offsets_past_the_end": (_raw_safetensors(p / "c.safetensors", bad_offsets, b"\x00" * 16), "safetensors"),
        "overlapping_tensors": (_raw_safetensors(p / "d.safetensors", overlap, b"\x00" * 24), "safetensors"),
        "object_dtype": (_raw_safetensors(p / "e.safetensors", json.dumps(
            {"w": {"dtype": "PY_OBJECT", "shape": [1], "data_offsets": [0, 8]}}).encode(), b"\x00" * 8), "safetensors"),
        "json_instead": (p / "f.safetensors", "JSON"),
    }
    (p / "a.safetensors").write_bytes(struct.pack("<Q", 2**62) + b"{}")  # claims an exabyte of header
    (p / "f.safetensors").write_text('{"format": "cosim-residual-gp/1", "weights": "x.pt"}')
    for name, meta, tensors, word in [
        ("no_cosim_header", {"other": "{}"}, _valid_tensors(), "header"),
        ("header_nan", {"cosim_gp": _header().replace('"noise": 0.1', '"noise": NaN')}, _valid_tensors(), "NaN"),
        ("header_not_object", {"cosim_gp": "[1, 2]"}, _valid_tensors(), "object"),
        ("wrong_schema", {"cosim_gp": _header(schema=99)}, _valid_tensors(), "schema"),
        ("shape_mismatch", {"cosim_gp": _header()}, {**_valid_tensors(), "out0.alpha": np.zeros(7)}, "out0.alpha"),
        ("nan_tensor", {"cosim_gp": _header()}, {**_valid_tensors(), "x_mean": np.full(3, np.nan)}, "finite"),
        ("missing_output", {"cosim_gp": _header(targets=["az", "ax"])}, _valid_tensors(), "outputs"),
        ("float32", {"cosim_gp": _header()}, {**_valid_tensors(), "x_std": np.ones(3, np.float32)}, "float64"),
    ]:
        path = p / f"{name}.safetensors"
        save_file(tensors, str(path), metadata=meta)
        cases[name] = (path, word)
    return cases


def test_malicious_safetensors_files_get_one_line_errors(tmp_path: Path) -> None:
    for name, (path, word) in _malicious(tmp_path).items():
        with pytest.raises(ConfigError) as err:
            load_gp(path, allow_stale=True)
        text = str(err.value)
        assert "\n" not in text and str(path) in text and word in text, (name, text)


def test_the_gp_nmpc_process_refuses_a_crafted_file_exit_2(tmp_path: Path) -> None:
    """Through the controller's command line: one line naming the file, exit 2, no traceback, nothing run."""
    marker = tmp_path / "pwned"
    path = _torch_file(tmp_path / "evil.safetensors", marker)
    proc = subprocess.run([sys.executable, "-m", "controllers.gp_nmpc", "--connect", "tcp/127.0.0.1:1", "--run",
                           "r", "--params", json.dumps({"model": str(path)})], capture_output=True, text=True,
                          timeout=120, cwd=REPO)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and str(path) in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr and not marker.exists()


def test_cosim_run_refuses_a_crafted_model_file_before_anything_starts(tmp_path: Path) -> None:
    """Through `cosim run`: the scenario's GP-NMPC names a torch.save file with a live payload; one line naming
    the scenario field and the file, exit 2, the payload never runs and no run directory is created."""
    marker = tmp_path / "pwned"
    model = _torch_file(tmp_path / "evil.safetensors", marker)
    scenario = tmp_path / "evil.toml"
    scenario.write_text(f'''name = "evil"
duration = 1.0
seed = 1
vehicle = "{REPO}/scenarios/vehicles/fiberthex.toml"
environment = "{REPO}/scenarios/environments/small_room.toml"

[reference]
kind = "hover"
position = [0.0, 0.0, 1.0]

[[controllers]]
name = "gp"
module = "controllers.gp_nmpc"
active = true
params = {{ model = "{model}" }}
''')
    out = tmp_path / "runs"
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(scenario), "--out", str(out)],
                          capture_output=True, text=True, timeout=180, cwd=REPO)
    lines = (proc.stdout + proc.stderr).strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stdout + proc.stderr
    assert "controllers[0].params.model" in lines[0] and "old GP model file" in lines[0] and "Traceback" not in lines[0]
    assert not marker.exists() and not (out.exists() and any(out.iterdir()))
