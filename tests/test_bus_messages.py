"""Bus messages: exact round trips, every rejection reason, and no exception but MessageError on any bytes."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from cosim.bus import keys
from cosim.bus.messages import (
    MAX_FORCES,
    VERSION,
    CommandMsg,
    ControlMsg,
    Message,
    MessageError,
    StateMsg,
    decode,
    encode,
)
from cosim.config import MAX_ROTORS

RNG = np.random.default_rng(20240501)


def state(**kw: object) -> StateMsg:
    fields: dict[str, object] = dict(run_id="run-1.a_B", tick=123456789012, t=493.827156, seq=2**64 - 1,
                                     pose=RNG.normal(size=13), reference=RNG.normal(size=10), budget_s=0.004,
                                     active="pid", applied=4.5 + RNG.normal(size=6))
    fields.update(kw)
    return StateMsg(**fields)  # type: ignore[arg-type]


def command(**kw: object) -> CommandMsg:
    fields: dict[str, object] = dict(run_id="r", tick=-3, t=-0.012, seq=0, controller="nmpc",
                                     forces=RNG.uniform(0, 12, size=6), solve_ms=2.75, status=1, sent_ns=2**64 - 2)
    fields.update(kw)
    return CommandMsg(**fields)  # type: ignore[arg-type]


def control(**kw: object) -> ControlMsg:
    fields: dict[str, object] = dict(run_id="r", tick=7, t=0.028, seq=5, action="swap",
                                     payload={"to": "gp", "nested": {"list": [1, 2.5, None, True, "ü"]}})
    fields.update(kw)
    return ControlMsg(**fields)  # type: ignore[arg-type]


def assert_same(a: Message, b: Message) -> None:
    assert type(a) is type(b)
    for name, va in vars(a).items():
        vb = vars(b)[name]
        if isinstance(va, np.ndarray):
            np.testing.assert_array_equal(va, vb)  # bit-exact: f64 on the wire
            assert vb.dtype == np.float64 and vb.flags.writeable
        else:
            assert va == vb, name


# -------------------------------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("msg", [
    state(), state(active="", budget_s=float("inf"), tick=0, t=0.0, seq=0), state(run_id="x" * 64),
    state(applied=np.zeros(0)), state(applied=np.arange(8.0)),
    command(), command(forces=np.zeros(0), status=0), command(forces=np.arange(8.0), status=2, solve_ms=0.0),
    control(), control(action="stop", payload={}), control(action="status", payload={"controller": "pid"}),
], ids=lambda m: type(m).__name__)
def test_round_trip(msg: Message) -> None:
    data = encode(msg)
    assert data[:2] == b"CS" and data[2] == VERSION == 3
    assert_same(decode(data), msg)
    assert_same(decode(bytearray(data)), msg)
    assert_same(decode(memoryview(data)), msg)


def test_messages_are_compact() -> None:
    assert len(encode(state(run_id="run1"))) < 290  # 49 of them the six applied forces
    assert len(encode(command(run_id="run1", forces=np.ones(8)))) <= 120  # 64 of them the eight forces


def test_force_limit_matches_the_plant() -> None:
    assert MAX_FORCES == MAX_ROTORS


# -------------------------------------------------------------------------------------------------- encoding


@pytest.mark.parametrize(("msg", "match"), [
    (state(run_id="a/b"), "run id"), (state(run_id=""), "run id"), (state(run_id="x" * 65), "run id"),
    (state(run_id="a*"), "run id"), (state(active="p id"), "active"), (state(pose=np.zeros(12)), "pose"),
    (state(reference=np.zeros((2, 5))), "reference"), (state(tick=2**63), "tick"), (state(seq=-1), "seq"),
    (command(forces=np.zeros(9)), "at most 8"), (command(controller=""), "controller"),
    (state(applied=np.zeros(9)), "at most 8"), (state(applied=np.zeros((2, 3))), "applied"),
    (command(status=3), "status"), (control(payload=[1]), "dict"),
    (control(payload={"x": float("nan")}), "Out of range"), (control(action="sw ap"), "action"),
    (control(payload={"x": "y" * 70000}), "JSON"),
])
def test_encode_rejects_unrepresentable(msg: Message, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        encode(msg)


def test_encode_lets_non_finite_values_through_for_decode_to_reject() -> None:
    """A faulty controller must be able to send NaN so that the master can count an invalid command."""
    data = encode(command(forces=np.full(6, np.nan)))
    with pytest.raises(MessageError, match="non-finite forces"):
        decode(data)


# -------------------------------------------------------------------------------------------------- rejections


def _patched(data: bytes, offset: int, new: bytes) -> bytes:
    return data[:offset] + new + data[offset + len(new):]


# Offsets in a message whose run id is "r" (1 byte): header 5 + run 1, then tick 8, t 8, seq 8 -> body at 30.
BODY = 5 + 1 + 24


@pytest.mark.parametrize(("data", "match"), [
    (b"", "truncated"),
    (b"C", "truncated"),
    (_patched(encode(command()), 0, b"XS"), "wrong magic"),
    (_patched(encode(command()), 2, b"\x01"), "version"),
    (_patched(encode(command()), 3, b"\x04"), "unknown kind"),
    (_patched(encode(command()), 3, b"\x00"), "unknown kind"),
    (_patched(encode(command()), 4, b"\x00"), "run id"),
    (_patched(encode(command()), 5, b"/"), "run id"),
    (_patched(encode(command()), 5, b"\xff"), "run id"),
    (_patched(encode(command()), 5 + 1 + 8, struct.pack("<d", float("nan"))), "non-finite sim time"),
    (encode(command())[:-1], "truncated"),
    (encode(command())[:BODY + 3], "truncated"),
    (encode(command()) + b"\x00", "oversized"),
    (encode(command()) + bytes(70000), "oversized"),
    (_patched(encode(command(forces=np.zeros(8))), BODY + 5, b"\x09"), "9 forces"),
    (_patched(encode(command()), BODY + 5, b"\xff"), "255 forces"),
    (encode(command(forces=np.array([1.0, np.inf, 2.0, 3.0]))), r"non-finite forces at index \[1\]"),
    (encode(command(solve_ms=float("nan"))), "solve_ms"),
    (encode(command(solve_ms=float("inf"))), "solve_ms"),
    (encode(command(solve_ms=-1.0)), "solve_ms"),
    # status is the byte before the 8-byte sent_ns
    (_patched(encode(command()), len(encode(command())) - 9, b"\x03"), "unknown status"),
    (encode(command(controller="a" * 64))[:-1], "truncated"),
    (encode(state(pose=np.r_[np.zeros(12), np.nan])), r"non-finite pose at index \[12\]"),
    (encode(state(reference=np.r_[np.zeros(9), -np.inf])), "non-finite reference"),
    (encode(state(budget_s=float("nan"))), "budget_s"),
    (encode(state(budget_s=-0.001)), "budget_s"),
    (encode(state(applied=np.r_[np.zeros(5), np.nan])), "non-finite applied forces"),
    (_patched(encode(state(applied=np.zeros(0))), len(encode(state(applied=np.zeros(0)))) - 1, b"\x09"),
     "9 applied forces"),
    (_patched(encode(state(run_id="r", active="pid")), BODY + 24 * 8 + 1, b"p d"), "active"),
    (encode(state(run_id="r"))[:BODY + 100], "truncated"),
    (encode(control(run_id="r", action="stop", payload={}))[:-1], "truncated"),
])
def test_decode_rejects(data: bytes, match: str) -> None:
    with pytest.raises(MessageError, match=match):
        decode(data)


def _control_with_body(body: bytes) -> bytes:
    head = encode(control(run_id="r", action="stop", payload={}))[: BODY + 1 + 4]  # up to the action "stop"
    return head + struct.pack("<I", len(body)) + body


@pytest.mark.parametrize(("body", "match"), [
    (b"{", "bad JSON"), (b"[1, 2]", "must be an object"), (b'"text"', "must be an object"),
    (b'{"x": NaN}', "NaN is not allowed"), (b'{"x": Infinity}', "Infinity"), (b"\xff\xfe", "bad JSON"),
    (b"[" * 30000 + b"]" * 30000, "bad JSON"), (b'{"x": ' + b"9" * 5000 + b"}", "bad JSON"),
])
def test_decode_rejects_bad_json(body: bytes, match: str) -> None:
    with pytest.raises(MessageError, match=match):
        decode(_control_with_body(body))


def test_oversized_json_length_field() -> None:
    data = encode(control(run_id="r", action="stop", payload={}))
    with pytest.raises(MessageError, match="oversized"):
        decode(_patched(data, BODY + 1 + 4, struct.pack("<I", 2**32 - 1)))


def test_decode_rejects_non_bytes() -> None:
    with pytest.raises(MessageError, match="expected bytes"):
        decode(12)  # type: ignore[arg-type]


def test_wrong_run_id_is_the_receivers_business() -> None:
    assert decode(encode(state(run_id="other"))).run_id == "other"


# -------------------------------------------------------------------------------------------------- fuzz


def _decode_or_reject(data: bytes) -> Message | None:
    try:
        return decode(data)
    except MessageError:
        return None  # any other exception fails the test


def test_random_bytes_only_raise_message_error() -> None:
    rng = np.random.default_rng(7)
    valid_heads = [encode(m)[:BODY] for m in (state(run_id="r"), command(run_id="r"), control(run_id="r"))]
    for i in range(12_000):
        data = rng.bytes(int(rng.integers(0, 400)))
        if i % 3 == 1 and len(data) >= 5:  # a plausible header
            data = b"CS" + bytes([VERSION]) + bytes([int(rng.integers(0, 5)), int(rng.integers(0, 66))]) + data[5:]
        elif i % 3 == 2:  # a valid header and stamp of each kind, so the fuzz reaches every body parser
            data = valid_heads[i % 9 // 3] + data
        _decode_or_reject(data)


def test_truncations_and_bit_flips_of_valid_messages() -> None:
    rng = np.random.default_rng(11)
    for msg in (state(), command(), control()):
        data = encode(msg)
        for n in range(len(data)):
            assert _decode_or_reject(data[:n]) is None, f"a {n}-byte prefix decoded"
        for _ in range(2000):
            flipped = bytearray(data)
            for _ in range(int(rng.integers(1, 4))):
                flipped[int(rng.integers(0, len(data)))] ^= 1 << int(rng.integers(0, 8))
            out = _decode_or_reject(bytes(flipped))
            if out is not None:  # a flip in a float or name may still be a valid message: then it is finite
                if isinstance(out, StateMsg):
                    assert np.isfinite(out.pose).all() and np.isfinite(out.reference).all()
                if isinstance(out, CommandMsg):
                    assert np.isfinite(out.forces).all() and out.forces.size <= MAX_FORCES


# -------------------------------------------------------------------------------------------------- keys


def test_keys() -> None:
    assert keys.state_key("r1") == "cosim/r1/state"
    assert keys.cmd_key("r1", "pid") == "cosim/r1/cmd/pid"
    assert keys.cmd_wildcard("r1") == "cosim/r1/cmd/*"
    assert keys.control_key("r1") == "cosim/r1/control"
    assert keys.alive_key("r1", "master") == "cosim/r1/alive/master"
    assert keys.alive_wildcard("r1") == "cosim/r1/alive/*"
    assert keys.status_key("r1") == "cosim/r1/status"
    assert keys.controller_status_key("r1", "pid") == "cosim/r1/status/pid"
    assert keys.controller_status_wildcard("r1") == "cosim/r1/status/*"
    assert keys.last_chunk("cosim/r1/cmd/gp-nmpc_2") == "gp-nmpc_2"


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "**", "a b", "x" * 65, "é", "a$b", "a?b", "a#b"])
def test_keys_reject_bad_names(bad: str) -> None:
    with pytest.raises(ValueError, match="must match"):
        keys.state_key(bad)
    with pytest.raises(ValueError, match="must match"):
        keys.cmd_key("run", bad)
