"""Property-based fuzzing (hypothesis) of the wire decoder and the file parsers.

Whatever the input, a parser either returns a valid object or raises its own error type (MessageError for the
wire, ConfigError for files) with a message — never another exception, never a non-finite number accepted.
"""

from __future__ import annotations

import contextlib
import json
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.bus.messages import CommandMsg, ControlMsg, MessageError, StateMsg, decode, encode
from cosim.config.environment import load_environment
from cosim.config.errors import ConfigError
from cosim.config.vehicle import load_vehicle
from cosim.identify.logs import load_log_map, read_log
from cosim.scenario.loading import load_scenario

FAST = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FILES = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
names = st.from_regex(r"[A-Za-z0-9_.-]{1,12}", fullmatch=True)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
_VALID = [
    encode(StateMsg("r", 3, 0.012, 4, np.arange(13.0), np.arange(10.0), 0.004, "pid", np.full(6, 4.5))),
    encode(CommandMsg("r", 3, 0.012, 5, "pid", np.full(6, 4.5), 0.2, 0, 123)),
    encode(ControlMsg("r", 0, 0.0, 1, "swap", {"controller": "pid"})),
]


def _check_decoded(msg: Any) -> None:
    for arr in (getattr(msg, a, None) for a in ("pose", "reference", "forces", "applied")):
        if arr is not None:
            assert np.all(np.isfinite(arr))
    for value in (getattr(msg, a, None) for a in ("t", "solve_ms")):
        if value is not None:
            assert math.isfinite(value)


@FAST
@given(st.binary(max_size=400))
def test_decoder_on_arbitrary_bytes(data: bytes) -> None:
    try:
        _check_decoded(decode(data))
    except MessageError as exc:
        assert str(exc)


@FAST
@given(st.sampled_from(_VALID), st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), min_size=1,
                                          max_size=6), st.integers(0, 40))
def test_decoder_on_mutated_valid_messages(base: bytes, flips: list[tuple[int, int]], cut: int) -> None:
    data = bytearray(base)
    for pos, value in flips:
        data[pos % len(data)] = value
    data = data[: max(0, len(data) - cut)] if cut % 3 == 0 else data
    with contextlib.suppress(MessageError):
        _check_decoded(decode(bytes(data)))


@FAST
@given(names, st.integers(0, 2**62), finite, st.integers(0, 2**63), names,
       st.lists(st.floats(0, 20), min_size=1, max_size=8), st.floats(0, 100))
def test_command_round_trip(run: str, tick: int, t: float, seq: int, name: str, forces: list[float],
                            solve: float) -> None:
    msg = decode(encode(CommandMsg(run, tick, t, seq, name, np.array(forces), solve)))
    assert isinstance(msg, CommandMsg) and (msg.run_id, msg.tick, msg.controller) == (run, tick, name)
    assert np.array_equal(msg.forces, np.array(forces)) and msg.t == t


json_values = st.recursive(st.none() | st.booleans() | st.integers() | finite | st.text(max_size=8),
                           lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner,
                                                                                        max_size=3), max_leaves=8)


@FAST
@given(names, st.dictionaries(st.text(max_size=8), json_values, max_size=4))
def test_control_round_trip(action: str, payload: dict[str, Any]) -> None:
    msg = decode(encode(ControlMsg("r", 0, 0.0, 1, action, payload)))
    assert isinstance(msg, ControlMsg) and msg.action == action and msg.payload == json.loads(json.dumps(payload))


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value) if math.isfinite(value) else ("nan" if value != value else ("inf" if value > 0 else "-inf"))
    if isinstance(value, str):
        return json.dumps(value)
    return "[" + ", ".join(_toml_value(v) for v in value) + "]"


scalars = st.booleans() | st.integers(-5, 20) | st.floats(-1e3, 1e3) | st.sampled_from([math.nan, math.inf]) | \
    st.text(max_size=6)
toml_values = scalars | st.lists(scalars | st.floats(-2, 2), max_size=9) | \
    st.lists(st.lists(st.floats(-1, 1), min_size=3, max_size=3), max_size=3)
VEHICLE_KEYS = ["name", "mass", "inertia", "rotor_radius", "torque_coefficient", "rotor_time_constant",
                "force_limits", "rotors", "colour"]
ENV_KEYS = ["floor", "ceiling", "walls", "effects", "wind"]


def _toml(data: dict[str, Any]) -> str:
    return "".join(f"{k} = {_toml_value(v)}\n" for k, v in data.items())


def _parse_file(loader: Any, text: str, suffix: str = ".toml") -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"fuzz{suffix}"
        path.write_text(text)
        try:
            loader(path)
        except ConfigError as exc:
            assert str(exc).strip() and "\n" not in str(exc).strip()  # one line


@FILES
@given(st.dictionaries(st.sampled_from(VEHICLE_KEYS), toml_values, max_size=8))
def test_vehicle_parser(data: dict[str, Any]) -> None:
    _parse_file(load_vehicle, _toml(data))


@FILES
@given(st.dictionaries(st.sampled_from(ENV_KEYS), toml_values, max_size=5))
def test_environment_parser(data: dict[str, Any]) -> None:
    _parse_file(load_environment, _toml(data))


@FILES
@given(st.text(max_size=300))
def test_scenario_and_map_parsers_on_arbitrary_text(text: str) -> None:
    _parse_file(load_scenario, text)
    _parse_file(load_log_map, text)


COLUMNS = ["t", "px", "py", "pz", "qw", "qx", "qy", "qz", "wx", "wy", "wz", "f1", "f2", "f3", "f4", "f5", "f6"]


@FILES
@given(st.lists(st.sampled_from(COLUMNS), min_size=1, max_size=18),
       st.lists(st.lists(st.sampled_from(["0", "1", "-1", "0.5", "nan", "inf", "", "x", "1e308", "4.5"]),
                         min_size=1, max_size=18), max_size=60))
def test_flight_log_reader(header: list[str], rows: list[list[str]]) -> None:
    text = ",".join(header) + "\n" + "".join(",".join(r) + "\n" for r in rows)
    _parse_file(lambda p: read_log(p), text, suffix=".csv")
