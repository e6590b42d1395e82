"""State -> command round trips between this process and real controller processes over real Zenoh sessions."""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Iterator

import numpy as np
import pytest

from cosim.bus.messages import CommandMsg, decode
from cosim.bus.session import check_endpoint, free_port, open_session, session_config, wait_for
from cosim.config.vehicle import Vehicle
from tests.bus_harness import REPO, BusMaster, finish

HOVER_FORCE = 4.531  # N per rotor, fiberthex: m g / sum of the axes' z components


@pytest.fixture
def master() -> Iterator[BusMaster]:
    m = BusMaster()
    yield m
    m.close()


def expect_command(master: BusMaster, run: str, name: str, tick: int, timeout: float = 2.0) -> CommandMsg:
    data = master.recv(run, name, timeout)
    assert data is not None, f"no command from {name} ({run}) for tick {tick} within {timeout} s"
    msg = decode(data)
    assert isinstance(msg, CommandMsg)
    assert (msg.run_id, msg.controller, msg.tick) == (run, name, tick)
    return msg


def test_hover_round_trip_and_stop(master: BusMaster, fiberthex: Vehicle) -> None:
    master.serve("hover")
    proc = master.spawn("controllers.geometric", "hover", "--name", "pid")
    master.wait_alive("hover", "pid")
    seqs = []
    for k in range(50):
        master.send_state("hover", k, active="pid")
        cmd = expect_command(master, "hover", "pid", k)
        assert cmd.t == pytest.approx(k * 0.004, abs=0) and cmd.status == 0
        assert cmd.forces.shape == (fiberthex.n_rotors,) and np.isfinite(cmd.forces).all()
        np.testing.assert_allclose(cmd.forces, HOVER_FORCE, atol=0.5)
        np.testing.assert_allclose(cmd.forces, fiberthex.hover_forces(), atol=1e-6)  # at the reference exactly
        assert 0 < cmd.solve_ms < 100
        seqs.append(cmd.seq)
    assert seqs == list(range(50))  # its own counter, one per command
    master.send_control("hover", "stop", {"controller": "someone-else"})
    master.send_state("hover", 50)
    expect_command(master, "hover", "pid", 50)  # a stop for another controller is not for it
    master.send_control("hover", "stop")
    rc, err = finish(proc, timeout=5)
    assert rc == 0, err
    assert err == ""  # quiet
    assert master.wait_gone("hover", "pid")


def test_runs_do_not_cross_talk(master: BusMaster) -> None:
    for run in ("runA", "runB"):
        master.serve(run)
    a = master.spawn("controllers.geometric", "runA", "--params", '{"position_frequency": 2.0}')
    b = master.spawn("controllers.geometric", "runB")
    master.wait_alive("runA", "pid")
    master.wait_alive("runB", "pid")
    master.send_state("runB", 7)
    expect_command(master, "runB", "pid", 7)
    # A state of run B pushed onto run A's key (a stale or misconfigured master) is dropped by run A's controller.
    master.send_state("runA", 8, run_id="runB")
    master.send_state("runA", 9)
    expect_command(master, "runA", "pid", 9)  # the next command it sends answers tick 9, not the foreign 8
    assert master.recv("runA", "pid", timeout=0.2) is None
    assert master.recv("runB", "pid", timeout=0.2) is None  # and B never saw A's states
    # Its status reply counts the foreign message.
    status = master.ask_status("runA")
    assert status.payload["controller"] == "pid" and status.payload["foreign"] == 1
    assert status.payload["states"] == 1 and status.payload["last_tick"] == 9
    for run, proc in (("runA", a), ("runB", b)):
        master.send_control(run, "stop", {"controller": "pid"})
        rc, err = finish(proc)
        assert rc == 0, err


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_exits_cleanly(master: BusMaster, sig: signal.Signals) -> None:
    master.serve("sig")
    proc = master.spawn("controllers.geometric", "sig")
    master.wait_alive("sig", "pid")
    master.send_state("sig", 0)
    expect_command(master, "sig", "pid", 0)
    proc.send_signal(sig)
    rc, err = finish(proc, timeout=5)
    assert rc == 0, err
    assert "Traceback" not in err
    assert master.wait_gone("sig", "pid")


def test_exits_when_the_master_goes(master: BusMaster) -> None:
    master.serve("mg")
    master.declare_master_token("mg")
    proc = master.spawn("controllers.geometric", "mg")
    master.wait_alive("mg", "pid")
    master.send_state("mg", 0)
    expect_command(master, "mg", "pid", 0)
    master.undeclare_master_token("mg")
    rc, err = finish(proc, timeout=5)
    assert rc == 0, err


def test_exits_when_idle(master: BusMaster) -> None:
    master.serve("idle")
    proc = master.spawn("controllers.geometric", "idle", "--idle-timeout", "0.5")
    master.wait_alive("idle", "pid")
    rc, err = finish(proc, timeout=5)
    assert rc == 0, err


def test_bad_params_exit_2_without_traceback() -> None:
    cmd = [sys.executable, "-m", "controllers.geometric", "--connect", f"tcp/127.0.0.1:{free_port()}",
           "--run", "bad", "--params", '{"position_frequency": 2.0, "no_such_gain": 1}']
    out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=30)
    assert out.returncode == 2
    assert out.stderr.startswith("error:") and "no_such_gain" in out.stderr
    assert "Traceback" not in out.stderr and out.stderr.count("\n") == 1


def test_session_only_uses_the_given_endpoints() -> None:
    config = session_config(listen=["tcp/127.0.0.1:7447"], connect=["tcp/localhost:1", "tcp/[::1]:2"])
    assert '"enabled":false' in config.get_json("scouting/multicast").replace(" ", "")
    assert config.get_json("listen/endpoints").replace(" ", "") == '["tcp/127.0.0.1:7447"]'
    assert config.get_json("connect/endpoints").replace(" ", "") == '["tcp/localhost:1","tcp/[::1]:2"]'
    for bad in ("127.0.0.1:7447", "udp/127.0.0.1:7447", "tcp/127.0.0.1", "tcp/127.0.0.1:99999", "tcp/a b:1",
                "tcp/127.0.0.1:0"):
        with pytest.raises(ValueError, match="endpoint"):
            check_endpoint(bad)
    with pytest.raises(TypeError):
        session_config(connect="tcp/127.0.0.1:7447")


def test_two_sessions_talk_in_process() -> None:
    """The session helper on its own: a listener and a connector exchange one sample (no controller)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    got: list[bytes] = []
    with open_session(listen=[endpoint]) as a, open_session(connect=[endpoint]) as b:
        sub = a.declare_subscriber("cosim/t/state", lambda s: got.append(s.payload.to_bytes()))
        pub = b.declare_publisher("cosim/t/state")
        assert wait_for(lambda: (pub.put(b"x"), bool(got))[1], 5.0, interval=0.05)
        sub.undeclare()
        pub.undeclare()
    assert got[0] == b"x"
