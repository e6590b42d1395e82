"""Only a run's own processes steer it: Zenoh usrpwd authentication + the master's ACL (cosim/bus/credentials.py).

Real sessions and processes throughout: the ACL is checked peer to peer on loopback, and a hostile process
attacks a lockstep thesis run (DO-NMPC active) that must end exactly as an unattacked one.
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cosim.bus import keys
from cosim.bus.credentials import CLI, RunCredentials, load_credentials, make_private_dir
from cosim.bus.session import free_port, open_session
from cosim.config.errors import ConfigError
from cosim.scenario.loading import load_scenario
from tests.master_helpers import REPO, SCENARIOS, deterministic_columns, events, run, run_in_thread, ticks

RUN = "acl"


def _listen(creds: RunCredentials, private: Path) -> tuple[Any, str, list[tuple[str, bytes]], list[str]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    master = open_session(listen=[endpoint], auth=creds.master_entries(private))
    got: list[tuple[str, bytes]] = []
    alive: list[str] = []
    master.declare_subscriber(f"cosim/{RUN}/**", lambda s: got.append((str(s.key_expr), s.payload.to_bytes())))
    master.liveliness().declare_subscriber(keys.alive_wildcard(RUN), lambda s: alive.append(str(s.key_expr)),
                                           history=True)
    return master, endpoint, got, alive


def test_acl_lets_each_participant_publish_only_its_own_keys(tmp_path: Path) -> None:
    creds = RunCredentials(RUN, ["a", "b"])
    master, endpoint, got, alive = _listen(creds, make_private_dir(tmp_path))
    a = open_session(connect=[endpoint], auth=creds.controller_entries("a"))
    cli = open_session(connect=[endpoint], auth=creds.entries_for(CLI))
    stranger = open_session(connect=[endpoint])
    impostor = open_session(connect=[endpoint], auth={**creds.controller_entries("b"),
                                                     "transport/auth/usrpwd/password": "guessed"})
    received: list[bytes] = []
    a.declare_subscriber(keys.state_key(RUN), lambda s: received.append(s.payload.to_bytes()))
    try:
        deadline = time.monotonic() + 10
        while len(list(master.info.peers_zid())) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)
        a.liveliness().declare_token(keys.alive_key(RUN, "a"))
        a.liveliness().declare_token(keys.alive_key(RUN, "b"))
        cli.liveliness().declare_token(keys.alive_key(RUN, "b"))
        for session, key, payload in [(a, keys.cmd_key(RUN, "a"), b"a-own"), (a, keys.cmd_key(RUN, "b"), b"a-as-b"),
                                      (a, keys.control_key(RUN), b"a-control"), (a, keys.state_key(RUN), b"a-state"),
                                      (cli, keys.control_key(RUN), b"cli-control"),
                                      (cli, keys.cmd_key(RUN, "a"), b"cli-as-a"),
                                      (stranger, keys.cmd_key(RUN, "a"), b"stranger"),
                                      (impostor, keys.cmd_key(RUN, "b"), b"impostor")]:
            session.put(key, payload)
        master.put(keys.state_key(RUN), b"state")
        time.sleep(1.0)
        assert len(list(master.info.peers_zid())) == 2  # the stranger and the impostor never got a session
        assert list(stranger.info.peers_zid()) == [] and list(impostor.info.peers_zid()) == []
        payloads = sorted(p for _, p in got if p != b"state")
        assert payloads == [b"a-own", b"cli-control"]
        assert set(alive) == {keys.alive_key(RUN, "a")}  # b's token from a or the CLI never arrives
        assert b"state" in received  # (a-state reached only a itself: Zenoh delivers to local subscribers)
    finally:
        for s in (a, cli, stranger, impostor, master):
            s.close()


def test_credential_files_are_private_and_checked(tmp_path: Path) -> None:
    creds = RunCredentials(RUN, ["a"])
    private = make_private_dir(tmp_path)
    creds.master_entries(private)
    files = creds.write_client_files(private, ["a"])
    assert stat.S_IMODE(private.stat().st_mode) == 0o700
    for path in [private / "usrpwd.txt", *files.values()]:
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert load_credentials(files["a"]) == creds.controller_entries("a")
    files["a"].chmod(0o644)
    with pytest.raises(ConfigError, match="mode 0600"):
        load_credentials(files["a"])
    assert len({*creds.passwords.values()}) == 2 and RunCredentials(RUN, ["a"]).passwords != creds.passwords


def test_a_started_controller_gets_its_password_by_pipe_not_argv_or_environment(tmp_path: Path) -> None:
    # 20 s: the run must outlast the /proc reads below (lockstep PID runs at ~5x real time over Zenoh).
    sc = load_scenario(SCENARIOS / "big_room_hover.toml").with_overrides(duration=20.0, mode="lockstep")
    master, thread, result = run_in_thread(sc, tmp_path)
    deadline = time.monotonic() + 60
    while getattr(master, "status", "") != "running" and time.monotonic() < deadline and thread.is_alive():
        time.sleep(0.05)
    passwords = set(master.fleet.credentials.passwords.values())
    leaked = []
    for p in master._procs:
        assert p.process is not None
        for what in ("cmdline", "environ"):
            data = Path(f"/proc/{p.process.pid}/{what}").read_bytes()
            leaked += [what for pw in passwords if pw.encode() in data]
    thread.join(120)
    assert "error" not in result, result
    assert leaked == []
    assert not (master.run_dir / "private").exists()  # discarded with the run


ATTACKED_S = 90.0  # s of the attacked lockstep run


def _attack_run(tmp_path: Path, seconds: float) -> tuple[dict[str, Any], Path, dict[str, Any]]:
    # 90 s: over Zenoh lockstep the pair runs at up to ~7x real time on a quiet machine (AVX2 BLASFEO), so the
    # scenario's own 30 s was over before a 4 s attack was.
    sc = load_scenario(SCENARIOS / "thesis_do_nmpc.toml").with_overrides(duration=ATTACKED_S, mode="lockstep")
    master, thread, result = run_in_thread(sc, tmp_path / "attacked", run_id="attacked")
    deadline = time.monotonic() + 120
    while getattr(master, "status", "") != "running" and time.monotonic() < deadline and thread.is_alive():
        time.sleep(0.02)
    assert master.status == "running", (master.status, result)
    hostile = subprocess.run([sys.executable, "-m", "tests.hostile_peer", master.endpoint, master.run_id, "do_nmpc",
                              "nmpc", "--seconds", str(seconds)], cwd=REPO, capture_output=True, text=True,
                             timeout=60, env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert hostile.returncode == 0, hostile.stderr
    report = json.loads(hostile.stdout.strip().splitlines()[-1])
    assert thread.is_alive(), "the hostile peer must overlap the run (make the run longer)"
    thread.join(300)
    assert "error" not in result, result
    return result["manifest"], master.run_dir, report


def test_a_hostile_peer_does_not_steer_a_lockstep_thesis_run(tmp_path: Path) -> None:
    manifest, run_dir, hostile = _attack_run(tmp_path, seconds=4.0)
    assert hostile["sent"]["commands"] > 1000 and hostile["sent"]["controls"] > 40
    assert hostile["peers_seen"] == 0  # refused at the handshake
    assert manifest["status"] == "completed" and manifest["ticks"] == round(ATTACKED_S / 0.004)
    assert manifest["bus"] == {"garbage": 0, "foreign": 0, "authenticated_sessions": 2}
    assert manifest["controllers"]["active_at_end"] == "do_nmpc"
    kinds = {e["event"] for e in events(run_dir)}
    assert not kinds & {"swap", "stop", "controller_joined", "controller_lost", "invalid_command"}
    df = ticks(run_dir)
    assert set(df["active"]) == {"do_nmpc"}
    late = df[df["t"] >= 2.0]
    err = np.abs(late[["true_px", "true_py", "true_pz"]].to_numpy() - late[["ref_px", "ref_py", "ref_pz"]].to_numpy())
    assert err.max() < 0.050
    # Nothing foreign reached the plant: the attacked run is the same, tick for tick, as an unattacked one.
    sc = load_scenario(SCENARIOS / "thesis_do_nmpc.toml").with_overrides(duration=ATTACKED_S, mode="lockstep")
    _, clean_dir = run(sc, tmp_path / "clean", run_id="clean")
    attacked, clean = deterministic_columns(df), deterministic_columns(ticks(clean_dir))
    assert attacked.equals(clean)


def test_cosim_stop_of_the_runs_owner_is_obeyed(tmp_path: Path) -> None:
    """The owner's CLI (credentials from the run's private directory) may stop the run; a stranger may not."""
    sc = load_scenario(SCENARIOS / "big_room_hover.toml").with_overrides(duration=300.0, mode="lockstep")
    master, thread, result = run_in_thread(sc, tmp_path, run_id="to-stop")
    deadline = time.monotonic() + 60
    while master.status != "running" and time.monotonic() < deadline and thread.is_alive():
        time.sleep(0.05)
    stop = subprocess.run([sys.executable, "-m", "cosim.cli", "stop", "to-stop", "--runs-dir", str(tmp_path)],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    thread.join(60)
    assert stop.returncode == 0, stop.stderr
    assert result["manifest"]["status"] == "stopped" and result["manifest"]["sim_time_s"] < 300
