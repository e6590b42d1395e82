"""GP residual learning from real run logs (real gpytorch on small data) and the GP-NMPC in closed loop."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.numpy import load_file, save_file

from controllers.gp_nmpc import prebuild
from cosim.config.errors import ConfigError
from cosim.config.vehicle import Vehicle
from cosim.gp.dataset import build_dataset
from cosim.gp.model_file import load_gp, save_gp
from cosim.gp.train import train_gp
from cosim.master.summary import position_error_mm
from tests.master_helpers import run, scenario, ticks

OFFSET = {"force_offset": {"enabled": True, "offsets": [0, 0, 2.6, 0, 0, 2.6]}, "noise": {"enabled": True}}
EXCURSION = {"kind": "waypoints", "points": [[0, 0, 1.0], [0.1, 0.0, 1.05], [0.0, 0.1, 0.95], [0, 0, 1.0]],
             "segment_time": 1.5}


@pytest.fixture(scope="module")
def collected(tmp_path_factory: pytest.TempPathFactory) -> Path:
    ctrl = [{"name": "nmpc", "module": "controllers.nmpc", "active": True}]
    sc = scenario(ctrl, duration=5.0, environment="environments/big_room.toml", effects=OFFSET, reference=EXCURSION)
    _, run_dir = run(sc, tmp_path_factory.mktemp("collect"))
    return run_dir


@pytest.fixture(scope="module")
def gp_file(collected: Path, fiberthex: Vehicle, tmp_path_factory: pytest.TempPathFactory) -> Path:
    data = build_dataset([collected], fiberthex, "position", stride=5)
    model, report = train_gp(data, inducing=20, iters=40)
    assert report["rmse_after"]["az"] < 0.5 * report["rmse_before"]["az"]  # the 2.6 N lift is learned
    path = tmp_path_factory.mktemp("gp") / "thesis.safetensors"
    save_gp(model, path, fiberthex, [collected], "position")
    return path


def test_dataset_residual_is_the_missing_lift(collected: Path, fiberthex: Vehicle) -> None:
    data = build_dataset([collected], fiberthex, "position", stride=5)
    assert data.feature_names == ["px", "py", "pz"] and data.target_names[:3] == ["ax", "ay", "az"]
    expected = 2 * 2.6 * fiberthex.rotors[2].axis[2] / fiberthex.mass  # vertical part of the two offsets / m
    assert np.median(data.targets[:, 2]) == pytest.approx(expected, rel=0.15)


def test_model_file_refuses_missing_foreign_stale_and_mismatched(gp_file: Path, fiberthex: Vehicle,
                                                                 crazyflie: Vehicle, tmp_path: Path) -> None:
    model = load_gp(gp_file, fiberthex)
    assert model.header["training_runs"] and model.header["samples"] > 500
    with pytest.raises(ConfigError, match="not found"):
        load_gp(tmp_path / "missing.safetensors", fiberthex)
    with pytest.raises(ConfigError, match="vehicle"):
        load_gp(gp_file, crazyflie)
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a model")
    with pytest.raises(ConfigError, match="not a GP model file"):
        load_gp(junk, fiberthex)
    with safe_open(str(gp_file), framework="numpy") as f:  # the header rewritten with the safetensors library
        header = json.loads(f.metadata()["cosim_gp"])
    header["nominal_model_hash"] = "0" * 16
    stale = tmp_path / "stale.safetensors"
    save_file(load_file(str(gp_file)), str(stale), metadata={"cosim_gp": json.dumps(header)})
    with pytest.raises(ConfigError, match="stale"):
        load_gp(stale, fiberthex)


def test_gp_nmpc_removes_much_of_the_nominal_offset(gp_file: Path, tmp_path: Path) -> None:
    # Compile the GP-NMPC's step first, as a user does (python -m controllers.gp_nmpc --prebuild): a GP just
    # trained is new code, and gcc on a loaded machine can take longer than the master's 30 s start-up wait.
    prebuild([str(gp_file)])
    hover = {"kind": "hover", "position": [0.0, 0.0, 1.0]}
    results = {}
    for name, module, params in [("nmpc", "controllers.nmpc", {}),
                                 ("gp_nmpc", "controllers.gp_nmpc", {"model": str(gp_file)})]:
        ctrl = [{"name": name, "module": module, "active": True, "params": params}]
        sc = scenario(ctrl, duration=3.0, environment="environments/big_room.toml", effects=OFFSET, reference=hover)
        manifest, run_dir = run(sc, tmp_path / name)
        assert manifest["status"] == "completed"
        results[name] = np.linalg.norm(np.median(position_error_mm(ticks(run_dir), 2.0), axis=0))  # mm
    assert results["gp_nmpc"] < 0.5 * results["nmpc"], results  # a small GP on 5 s of data: a first step


def test_gp_nmpc_with_a_missing_model_exits_2_naming_it(tmp_path: Path) -> None:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "controllers.gp_nmpc", "--connect", "tcp/127.0.0.1:1", "--run",
                           "r", "--params", '{"model": "nope.pt"}'], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "nope.pt" in proc.stderr and "Traceback" not in proc.stderr


def test_identify_hands_its_residual_gp_to_the_gp_nmpc(collected: Path, fiberthex: Vehicle, tmp_path: Path) -> None:
    """`cosim identify`'s "what is left" GP is the one GP model file: it loads for this vehicle and the GP-NMPC
    builds with it; every output it uses lowers the held-out residual RMS."""
    from controllers.gp_nmpc import GPNMPCController
    from cosim.identify import run_identification
    from tests.master_helpers import SCENARIOS

    outcome = run_identification(collected / "ticks.parquet", SCENARIOS / "vehicles" / "fiberthex.toml",
                                 SCENARIOS / "environments" / "big_room.toml", out_dir=tmp_path / "id")
    model = load_gp(outcome.files["gp"], fiberthex)
    assert model.feature_names == ["px", "py", "pz", "vx", "vy", "vz"]
    assert model.target_names == ["ax", "ay", "az", "alx", "aly", "alz"]
    before, after = model.header["rmse_before"], model.header["rmse_after"]
    assert all(after[n] < before[n] for n in model.header["used"]), (before, after)
    GPNMPCController(fiberthex, 0.004, {"model": str(outcome.files["gp"])})  # builds with it


def test_gp_do_nmpc_feeds_the_observer_only_what_the_gp_does_not_know(gp_file: Path, tmp_path: Path) -> None:
    """The GP knows the 2.6 N on rotors 3 and 6; 1 N more on rotor 1 is new. The observer sees both, and only the
    new part may reach the prediction as a per-rotor disturbance (nothing counted twice)."""
    from controllers.gp_do_nmpc import GPDONMPCController
    from cosim.master.closed_loop import fly
    from cosim.physics.prediction import quaternion_to_euler
    from cosim.sdk import Measurement

    ctrl = [{"name": "c", "module": "controllers.gp_do_nmpc", "active": True,
             "params": {"model": str(gp_file), "hold_time": 0.5}}]
    sc = scenario(ctrl, duration=4.0, environment="environments/big_room.toml",
                  effects={"force_offset": {"enabled": True, "offsets": [1.0, 0, 2.6, 0, 0, 2.6]}},
                  reference={"kind": "hover", "position": [0.0, 0.0, 1.0]}, initial={"position": [0.0, 0.0, 1.0]})
    flight = fly(sc, tmp_path)
    assert flight.manifest["status"] == "completed"
    controller = flight.controllers["c"]
    assert isinstance(controller, GPDONMPCController)
    last = flight.ticks.iloc[-1]  # the measurement of the controller's last step
    pose = [np.array([last[c] for c in cols], dtype=float) for cols in
            (("px", "py", "pz"), ("qw", "qx", "qy", "qz"), ("vx", "vy", "vz"), ("wx", "wy", "wz"))]
    m = Measurement(int(last["tick"]), float(last["t"]), *pose, np.array([0.0, 0.0, 1.0]), np.zeros(3),
                    np.zeros(3), 0.0, sc.timing.period, True)
    d = controller.model_params(m, quaternion_to_euler(m.q))[:6]
    assert abs(d[0] - 1.0) < 0.35, d  # the new 1 N on rotor 1, from the observer
    assert abs(d[2]) < 0.8 and abs(d[5]) < 0.8, d  # the GP's 2.6 N on rotors 3 and 6 is not fed again
    assert np.linalg.norm(flight.position_error_mm()[-1]) < 10.0  # and it holds position


def test_train_gp_command_writes_the_model_and_prints_the_heldout_error(collected: Path, fiberthex: Vehicle,
                                                                        tmp_path: Path) -> None:
    import typer
    from typer.testing import CliRunner

    from cosim.gp.commands import train_gp_cmd

    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.command("train-gp")(train_gp_cmd)
    app.command("noop")(lambda: None)  # two commands: typer keeps the sub-command name
    out = tmp_path / "m.safetensors"
    args = ["train-gp", str(collected), "-o", str(out), "--inducing", "10", "--iters", "5", "--stride", "5"]
    result = CliRunner().invoke(app, [*args, "--hyper-spacing", "0.1"])
    assert result.exit_code == 0, result.output
    assert "held-out residual RMS" in result.output and "az" in result.output
    assert "hyperparameters fitted on" in result.output
    model = load_gp(out, fiberthex)
    assert model.header["hyper_spacing_s"] == 0.1 and model.header["training_runs"] == [str(collected)]
    bad = CliRunner().invoke(app, ["train-gp", str(tmp_path / "nope"), "-o", str(tmp_path / "x.safetensors")])
    assert bad.exit_code != 0 and "no manifest.json" in bad.output and "Traceback" not in bad.output
    assert not (tmp_path / "x.safetensors").exists()
    sparse = CliRunner().invoke(app, [*args, "--hyper-spacing", "9"])
    assert sparse.exit_code != 0 and "apart for the hyperparameters" in sparse.output


def test_a_feature_set_from_a_file_trains_and_builds_into_the_gp_nmpc(collected: Path, fiberthex: Vehicle,
                                                                      tmp_path: Path) -> None:
    from controllers.gp_nmpc import GPNMPCController

    sets = Path(__file__).resolve().parents[1] / "scenarios/gp/feature_sets.toml"
    data = build_dataset([collected], fiberthex, "velocity", stride=5, sets_file=sets)
    assert data.feature_names == ["px", "py", "pz", "vx", "vy", "vz"]
    df = ticks(collected)
    mid = np.searchsorted(df["t"].to_numpy(), data.t)  # the features are the measured state at the window middle
    np.testing.assert_allclose(data.features[:, 5], df["vz"].to_numpy()[mid], atol=1e-12)
    model, _ = train_gp(data, inducing=10, iters=5)
    path = tmp_path / "velocity.safetensors"
    save_gp(model, path, fiberthex, [collected], "velocity")
    ctrl = GPNMPCController(fiberthex, 0.004, {"model": str(path)})
    assert ctrl.gp.feature_names == data.feature_names


def test_the_mean_only_function_equals_the_mean_of_mean_and_variance(gp_file: Path, fiberthex: Vehicle) -> None:
    model = load_gp(gp_file, fiberthex)
    both, mean_only = model.numeric(), model.numeric_mean()
    rng = np.random.default_rng(0)
    for s in rng.normal(size=(20, len(model.feature_names))) * 0.2 + [0, 0, 1.0]:
        np.testing.assert_allclose(np.asarray(mean_only(s)).ravel(), np.asarray(both(s)[0]).ravel(), rtol=1e-12,
                                   atol=1e-12)


def test_a_swap_from_nominal_to_gp_nmpc_mid_run_is_bumpless(gp_file: Path, tmp_path: Path) -> None:
    """The thesis case, nominal NMPC active and the GP-NMPC standby, swapped at 1.5 s through the real master.
    The two settle ~1 N apart on rotors 3 and 6 (the GP knows the 2.6 N); the standby's rotor-force state follows
    the applied forces, so at the swap the applied forces move by one period's rate only. Bound: no rotor's
    applied force steps by more than 0.2 N per tick at the swap or in the 50 ticks after it (measured: 0.148 N at
    the swap tick, falling after; a standby flying its own rotor-force state would step by ~1 N)."""
    ctrls = [{"name": "nmpc", "module": "controllers.nmpc", "active": True},
             {"name": "gp", "module": "controllers.gp_nmpc", "params": {"model": str(gp_file)}}]
    swap = [{"at": 1.5, "action": "swap", "controller": "gp"}]
    sc = scenario(ctrls, duration=2.5, environment="environments/big_room.toml", effects=OFFSET, events=swap)
    manifest, run_dir = run(sc, tmp_path)
    assert manifest["status"] == "completed"
    df = ticks(run_dir)
    k = 375  # 1.5 s at 250 Hz
    assert df["active"].iloc[k - 1] == "nmpc" and df["active"].iloc[k] == "gp"
    applied = df[[f"f{i}" for i in range(1, 7)]].to_numpy()
    steps = np.abs(np.diff(applied[k - 1 : k + 51], axis=0)).max(axis=1)
    assert steps.max() <= 0.2, steps
    # ... while the GP-NMPC's own steady state is far from the nominal's: it does move the forces, gradually
    moved = np.abs(applied[-1] - applied[k - 1])
    assert moved[2] > 0.5 and moved[5] > 0.5, moved


def test_the_casadi_gp_mean_equals_gpytorchs_prediction(collected: Path, gp_file: Path, fiberthex: Vehicle) -> None:
    """The model file's closed-form posterior (what the NMPC embeds) against gpytorch's own SGPR prediction with
    the same hyperparameters, inducing points and training data, at held-out states: equal to 1e-6 m/s² for every
    output the NMPC uses."""
    import gpytorch

    from cosim.gp.train import _Sgpr

    model = load_gp(gp_file, fiberthex)
    data = build_dataset([collected], fiberthex, "position", stride=5)
    order = np.argsort(data.t, kind="stable")
    X, Y = data.features[order], data.targets[order]
    split = int(len(X) * 0.8)  # train_gp's split (heldout_fraction 0.2)
    xt = torch.tensor((X[:split] - model.x_mean) / model.x_std)
    xs = torch.tensor((X[split:] - model.x_mean) / model.x_std)
    casadi_mean = np.asarray(model.numeric_mean().map(len(xs))(X[split:].T)).T
    used = [k for k, out in enumerate(model.outputs) if out.used]  # the NMPC gets 0 for the others
    assert used
    for k in used:
        out = model.outputs[k]
        yt = torch.tensor(Y[:split, k] / model.y_std[k])
        likelihood = gpytorch.likelihoods.GaussianLikelihood().double()
        gp = _Sgpr(xt, yt, torch.tensor(out.Z), likelihood, torch.zeros(xt.shape[1], dtype=torch.float64)).double()
        gp.base.base_kernel.lengthscale = torch.tensor(out.lengthscale)
        gp.base.outputscale = torch.tensor(out.outputscale)
        gp.mean_module.constant = torch.tensor(out.mean)
        likelihood.noise = torch.tensor(out.noise)
        gp.eval()
        likelihood.eval()
        # Cholesky throughout (above 800 points gpytorch would switch to iterative solves), and SGPR's own
        # (Titsias) predictive mean, the one the model file holds: by default gpytorch's eval adds a FITC-like
        # diagonal correction to the training covariance (sgpr_diagonal_correction), 1.2e-5 m/s² off here.
        with torch.no_grad(), gpytorch.settings.max_cholesky_size(10**6), \
                gpytorch.settings.sgpr_diagonal_correction(False):
            reference = gp(xs).mean.numpy() * model.y_std[k]
        np.testing.assert_allclose(casadi_mean[:, k], reference, atol=1e-6, rtol=0, err_msg=out.name)
