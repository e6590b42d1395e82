"""The shared controller runtime under injected faults (controllers/faulty.py, a real process), and its CLI."""

from __future__ import annotations

import json
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from controllers.faulty import GARBAGE_PREFIX, FaultyController
from controllers.geometric import GeometricProcess
from cosim.bus.messages import CommandMsg, MessageError, decode
from cosim.sdk import run_controller
from tests.bus_harness import REPO, BusMaster, finish

SLOW_MS = 40.0
FAULTS = {
    "slow_ticks": [3, 6], "slow_ms": SLOW_MS, "nan_ticks": [9], "garbage_ticks": [11], "wrong_length_ticks": [13],
    "raise_ticks": [15, 16], "degraded_ticks": [18], "failed_ticks": [19], "die_at_tick": 25,
    "position_frequency": 2.5,  # gains pass through to the geometric controller
}
SILENT = {15, 16}
LAST = 24


@dataclass
class FaultyRun:
    replies: dict[int, bytes | None] = field(default_factory=dict)
    gone: bool = False
    rc: int | None = None
    stderr: str = ""


@pytest.fixture(scope="module")
def faulty_run() -> Iterator[FaultyRun]:
    """Drive one faulty controller through every fault, lockstep, then let it die."""
    master = BusMaster()
    try:
        master.serve("f")
        proc = master.spawn("controllers.faulty", "f", "--params", json.dumps(FAULTS))
        master.wait_alive("f", "faulty")
        out = FaultyRun()
        for k in range(LAST + 1):
            master.send_state("f", k, active="faulty")
            out.replies[k] = master.recv("f", "faulty", timeout=0.3 if k in SILENT else 2.0)
        master.send_state("f", LAST + 1, active="faulty")
        out.gone = master.wait_gone("f", "faulty", timeout=5.0)
        out.rc, out.stderr = finish(proc, timeout=5.0)
        out.replies[LAST + 1] = master.recv("f", "faulty", timeout=0.1)
        yield out
    finally:
        master.close()


def command(run: FaultyRun, tick: int) -> CommandMsg:
    data = run.replies[tick]
    assert data is not None, f"no reply for tick {tick}"
    msg = decode(data)
    assert isinstance(msg, CommandMsg) and msg.tick == tick
    return msg


def test_slow_ticks_report_their_solve_time(faulty_run: FaultyRun) -> None:
    for k in (3, 6):
        assert command(faulty_run, k).solve_ms >= SLOW_MS
    fast = [command(faulty_run, k).solve_ms for k in (0, 1, 2, 4, 5, 7, 8, 10, 12, 14, 17, 20)]
    assert max(fast) < SLOW_MS


def test_nan_forces_are_sent_and_rejected_by_decode(faulty_run: FaultyRun) -> None:
    data = faulty_run.replies[9]
    assert data is not None
    with pytest.raises(MessageError, match="non-finite forces"):
        decode(data)


def test_garbage_is_sent_and_rejected_by_decode(faulty_run: FaultyRun) -> None:
    data = faulty_run.replies[11]
    assert data is not None and data.startswith(GARBAGE_PREFIX)
    with pytest.raises(MessageError):
        decode(data)


def test_wrong_length_decodes_with_n_plus_one_forces(faulty_run: FaultyRun) -> None:
    assert command(faulty_run, 13).forces.shape == (7,)
    assert command(faulty_run, 12).forces.shape == (6,)


def test_step_exception_publishes_nothing_and_is_printed_once(faulty_run: FaultyRun) -> None:
    assert faulty_run.replies[15] is None and faulty_run.replies[16] is None
    assert command(faulty_run, 17).status == 0  # it carries on
    # One line naming the tick, then the traceback once (it is in the controller's own log); tick 16's
    # identical error prints nothing.
    assert faulty_run.stderr.count("step() raised RuntimeError: injected fault (raise_ticks)") == 1
    assert "tick 15" in faulty_run.stderr and "tick 16" not in faulty_run.stderr
    assert faulty_run.stderr.count("Traceback (most recent call last)") == 1


def test_status_is_reported_per_tick(faulty_run: FaultyRun) -> None:
    assert [command(faulty_run, k).status for k in (17, 18, 19, 20)] == [0, 1, 2, 0]
    assert np.isfinite(command(faulty_run, 19).forces).all()


def test_sequence_numbers_increase(faulty_run: FaultyRun) -> None:
    seqs = [command(faulty_run, k).seq for k in range(LAST + 1) if k not in (*SILENT, 9, 11)]
    assert seqs == sorted(set(seqs))


def test_death_removes_the_liveliness_token(faulty_run: FaultyRun) -> None:
    assert faulty_run.gone
    assert faulty_run.rc == 1
    assert faulty_run.replies[LAST + 1] is None


# ------------------------------------------------------------------------------------------- separate processes


@pytest.fixture
def master() -> Iterator[BusMaster]:
    m = BusMaster()
    yield m
    m.close()


def test_only_the_newest_state_is_answered(master: BusMaster) -> None:
    master.serve("n")
    proc = master.spawn("controllers.faulty", "n", "--params", '{"slow_ticks": [0], "slow_ms": 300}')
    master.wait_alive("n", "faulty")
    master.send_state("n", 0)
    time.sleep(0.1)
    for k in range(1, 6):  # ticks 1..5 arrive while tick 0 is still being solved
        master.send_state("n", k)
    first, second = master.recv("n", "faulty", 3.0), master.recv("n", "faulty", 2.0)
    assert first is not None and second is not None
    assert [decode(first).tick, decode(second).tick] == [0, 5]
    assert master.recv("n", "faulty", 0.2) is None
    status = master.ask_status("n", {"controller": ["faulty"]})
    assert status.payload["skipped"] == 4 and status.payload["commands"] == 2
    master.send_control("n", "stop")
    rc, err = finish(proc)
    assert rc == 0, err


def test_sigterm_ends_a_hung_step(master: BusMaster) -> None:
    master.serve("h")
    proc = master.spawn("controllers.faulty", "h", "--params", '{"hang_from_tick": 2}')
    master.wait_alive("h", "faulty")
    for k in range(2):
        master.send_state("h", k)
        assert master.recv("h", "faulty", 2.0) is not None
    master.send_state("h", 2)
    assert master.recv("h", "faulty", 0.3) is None
    proc.send_signal(signal.SIGTERM)
    rc, err = finish(proc, timeout=3)
    assert rc == 0, err
    assert master.wait_gone("h", "faulty")


# ------------------------------------------------------------------------------------------- command line (in process)


def _bad_vehicle(tmp_path: Path) -> str:
    text = (REPO / "scenarios" / "vehicles" / "fiberthex.toml").read_text()
    path = tmp_path / "v.toml"
    path.write_text(text.replace("mass = 2.4", "mass = -1.0"))
    assert "mass = -1.0" in path.read_text()
    return str(path)


OK = ["--connect", "tcp/127.0.0.1:7447", "--run", "r"]


@pytest.mark.parametrize(("cls", "argv", "expect"), [
    (GeometricProcess, ["--run", "r"], "--connect"),
    (GeometricProcess, ["--connect", "tcp/127.0.0.1:7447"], "--run"),
    (GeometricProcess, ["--connect", "127.0.0.1:7447", "--run", "r"], "tcp/HOST:PORT"),
    (GeometricProcess, [*OK[:3], "a/b"], "--run"),
    (GeometricProcess, [*OK, "--name", "x y"], "--name"),
    (GeometricProcess, [*OK, "--name", "master"], "reserved"),
    (GeometricProcess, [*OK, "--period", "-0.004"], "--period"),
    (GeometricProcess, [*OK, "--period", "fast"], "--period"),
    (GeometricProcess, [*OK, "--idle-timeout", "nan"], "--idle-timeout"),
    (GeometricProcess, [*OK, "--bogus"], "--bogus"),
    (GeometricProcess, [*OK, "--params", "{position_frequency: 2}"], "--params: not valid JSON"),
    (GeometricProcess, [*OK, "--params", "[1, 2]"], "--params: must be a JSON object"),
    (GeometricProcess, [*OK, "--params", '{"position_frequency": NaN}'], "NaN"),
    (GeometricProcess, [*OK, "--params", '{"position_frequency": "fast"}'], "--params.position_frequency"),
    (GeometricProcess, [*OK, "--params", '{"kp": 1}'], "unknown parameter 'kp'"),
    (GeometricProcess, [*OK, "--vehicle", "no/such/file.toml"], "file.toml: file not found"),
    (GeometricProcess, [*OK, "--vehicle", "BAD_VEHICLE"], "v.toml: mass"),
    (FaultyController, [*OK, "--params", '{"slow_ticks": 3}'], "--params.slow_ticks"),
    (FaultyController, [*OK, "--params", '{"die_at_tick": 2.5}'], "--params.die_at_tick"),
    (FaultyController, [*OK, "--params", '{"slow_ms": -1}'], "--params.slow_ms"),
    (FaultyController, [*OK, "--params", '{"no_such": 1}'], "unknown parameter 'no_such'"),
])
def test_bad_command_lines_exit_2_with_one_line(cls: type, argv: list[str], expect: str, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    argv = [_bad_vehicle(tmp_path) if a == "BAD_VEHICLE" else a for a in argv]
    assert run_controller(cls, argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert expect in err
