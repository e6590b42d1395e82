"""The three bus messages, as compact little-endian ``struct`` records.

A state goes out every tick to every controller and a command comes back from each, so the per-tick messages
are fixed binary layouts (about 250 bytes, no parsing) rather than JSON; only the rare control message carries a
JSON body. The layout of every field, units and what a receiver does with another version: docs/wire.md.

:func:`encode` checks structure only (lengths, names, integer ranges) — a faulty controller must be able to send
a NaN so that the master sees it. :func:`decode` checks structure *and* values, and on any input whatsoever
either returns a message or raises :class:`MessageError`, so a receiver never acts on a non-finite number.
Whether the run id is the receiver's own is the receiver's check.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from cosim.bus.keys import NAME_PATTERN

MAGIC: Final = b"CS"
VERSION: Final = 3  # 2: commands carry sent_ns; 3: states carry the applied command
KIND_STATE: Final = 1
KIND_COMMAND: Final = 2
KIND_CONTROL: Final = 3
#: Most rotor forces a command may carry (the plant FMU's MAX_ROTORS).
MAX_FORCES: Final = 8
POSE_LEN: Final = 13
REFERENCE_LEN: Final = 10
#: Largest JSON body of a control message, bytes.
MAX_JSON: Final = 65536
STATUS_OK, STATUS_DEGRADED, STATUS_FAILED = 0, 1, 2

_HEAD = struct.Struct("<2sBBB")  # magic, version, kind, run id length
_STAMP = struct.Struct("<qdQ")  # tick, t, seq
_F64 = struct.Struct("<d")
_U8 = struct.Struct("<B")
_U32 = struct.Struct("<I")
_CMD_TAIL = struct.Struct("<dBQ")  # solve_ms, status, sent_ns
_I64 = (-(2**63), 2**63 - 1)
_U64_MAX = 2**64 - 1
_MAX_MESSAGE = _HEAD.size + 64 + _STAMP.size + 1 + 64 + _U32.size + MAX_JSON
_F8 = np.dtype("<f8")
_FLOATS = {n: struct.Struct(f"<{n}d") for n in (*range(MAX_FORCES + 1), POSE_LEN + REFERENCE_LEN + 1)}


class MessageError(ValueError):
    """Bytes that are not a valid message of this protocol version; the text says what is wrong."""


class VersionError(MessageError):
    """A message of another protocol version: refused whole (docs/wire.md, "Versions"); ``version`` is its own."""

    def __init__(self, version: int) -> None:
        super().__init__(f"unsupported version {version} (this end speaks {VERSION}; docs/wire.md)")
        self.version = version


@dataclass(frozen=True, eq=False)
class StateMsg:
    """Master -> controllers, once per tick: the measured state and the reference.

    ``pose`` (13): px py pz qw qx qy qz vx vy vz wx wy wz — *measured* world position and velocity, body -> world
    quaternion, body rates. ``reference`` (10): p(3), v(3), a(3), yaw. ``budget_s``: the time the controller has for
    this tick (``inf``: no deadline). ``active``: the controller whose command will be applied ("" if none).
    ``applied`` (0..8): the rotor forces applied over the last period (N) — what a standby tracks so that a swap
    to it is bumpless, and what an observer must integrate rather than its own proposals.
    """

    run_id: str
    tick: int
    t: float
    seq: int
    pose: np.ndarray
    reference: np.ndarray
    budget_s: float
    active: str
    applied: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True, eq=False)
class CommandMsg:
    """Controller -> master, once per state: rotor forces (N), the measured solve time and a status
    (0 ok, 1 degraded / solver warning, 2 failed); tick and t echo the state it answers."""

    run_id: str
    tick: int
    t: float
    seq: int
    controller: str
    forces: np.ndarray
    solve_ms: float
    status: int = STATUS_OK
    #: The sender's ``time.perf_counter_ns()`` (CLOCK_MONOTONIC) as it sent the command, 0 if unknown: on the
    #: master's host it tells a command that left in time and was received late from one that left late.
    sent_ns: int = 0


@dataclass(frozen=True, eq=False)
class ControlMsg:
    """Rare messages ("swap", "stop", "status" ...) with a JSON-object payload."""

    run_id: str
    tick: int
    t: float
    seq: int
    action: str
    payload: dict[str, Any] = field(default_factory=dict)


Message = StateMsg | CommandMsg | ControlMsg


# ---------------------------------------------------------------------------------------------------- encoding


def _name_bytes(value: str, what: str, *, allow_empty: bool = False) -> bytes:
    if allow_empty and value == "":
        return b"\x00"
    if not isinstance(value, str) or NAME_PATTERN.fullmatch(value) is None:
        raise ValueError(f"invalid {what} {value!r}: must match [A-Za-z0-9_.-]{{1,64}}")
    raw = value.encode("ascii")
    return _U8.pack(len(raw)) + raw


def _header(kind: int, msg: Message) -> bytes:
    if not isinstance(msg.tick, (int, np.integer)) or not _I64[0] <= msg.tick <= _I64[1]:
        raise ValueError(f"tick must be an int64 (got {msg.tick!r})")
    if not isinstance(msg.seq, (int, np.integer)) or not 0 <= msg.seq <= _U64_MAX:
        raise ValueError(f"seq must be a uint64 (got {msg.seq!r})")
    run = _name_bytes(msg.run_id, "run id")
    return _HEAD.pack(MAGIC, VERSION, kind, run[0]) + run[1:] + _STAMP.pack(int(msg.tick), float(msg.t), int(msg.seq))


def _vector(value: Any, n: int | None, what: str) -> np.ndarray:
    a = np.asarray(value, dtype=_F8)
    if a.ndim != 1 or (n is not None and a.size != n):
        raise ValueError(f"{what} must be a 1-D array of {n if n is not None else 'n'} numbers (shape {a.shape})")
    return a


def encode(msg: Message) -> bytes:
    """Serialise a message; raise ValueError if its structure cannot be represented (see module doc)."""
    if isinstance(msg, StateMsg):
        pose = _vector(msg.pose, POSE_LEN, "pose")
        ref = _vector(msg.reference, REFERENCE_LEN, "reference")
        applied = _vector(msg.applied, None, "applied")
        if applied.size > MAX_FORCES:
            raise ValueError(f"a state carries at most {MAX_FORCES} applied forces (got {applied.size})")
        return b"".join((
            _header(KIND_STATE, msg), pose.tobytes(), ref.tobytes(), _F64.pack(float(msg.budget_s)),
            _name_bytes(msg.active, "active controller name", allow_empty=True), _U8.pack(applied.size),
            applied.tobytes(),
        ))
    if isinstance(msg, CommandMsg):
        forces = _vector(msg.forces, None, "forces")
        if forces.size > MAX_FORCES:
            raise ValueError(f"a command carries at most {MAX_FORCES} forces (got {forces.size})")
        if msg.status not in (STATUS_OK, STATUS_DEGRADED, STATUS_FAILED):
            raise ValueError(f"status must be 0, 1 or 2 (got {msg.status!r})")
        return b"".join((
            _header(KIND_COMMAND, msg), _name_bytes(msg.controller, "controller name"), _U8.pack(forces.size),
            forces.tobytes(), _CMD_TAIL.pack(float(msg.solve_ms), int(msg.status), int(msg.sent_ns)),
        ))
    if isinstance(msg, ControlMsg):
        if not isinstance(msg.payload, dict):
            raise ValueError(f"control payload must be a dict (got {type(msg.payload).__name__})")
        body = json.dumps(msg.payload, allow_nan=False, separators=(",", ":")).encode("utf-8")
        if len(body) > MAX_JSON:
            raise ValueError(f"control payload is {len(body)} bytes of JSON, at most {MAX_JSON} allowed")
        return b"".join((_header(KIND_CONTROL, msg), _name_bytes(msg.action, "action"), _U32.pack(len(body)), body))
    raise TypeError(f"not a bus message: {type(msg).__name__}")


# ---------------------------------------------------------------------------------------------------- decoding


class _Reader:
    """Sequential reads from a buffer; running past its end raises MessageError naming the field."""

    __slots__ = ("data", "pos")

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.pos = 0

    def take(self, n: int, what: str) -> int:
        start = self.pos
        if start + n > len(self.data):
            raise MessageError(f"truncated: {len(self.data)} bytes end inside {what}")
        self.pos = start + n
        return start

    def unpack(self, s: struct.Struct, what: str) -> tuple[Any, ...]:
        return s.unpack_from(self.data, self.take(s.size, what))

    def floats(self, n: int, what: str) -> tuple[float, ...]:
        # struct, not np.frombuffer: numpy's per-call overhead dominates for a few numbers, especially on a cold
        # core right after a wake-up (measured in the controller process: 39 µs vs 10 µs a state message).
        s = _FLOATS.get(n) or struct.Struct(f"<{n}d")
        return s.unpack_from(self.data, self.take(s.size, what))

    def name(self, what: str, *, allow_empty: bool = False) -> str:
        (n,) = self.unpack(_U8, f"{what} length")
        raw = self.data[self.take(n, what) : self.pos]
        if allow_empty and n == 0:
            return ""
        text = raw.decode("ascii", errors="replace")
        if NAME_PATTERN.fullmatch(text) is None:
            raise MessageError(f"invalid {what} {text!r}")
        return text


def _finite(values: tuple[float, ...], what: str) -> np.ndarray:
    if not all(map(math.isfinite, values)):
        bad = [i for i, x in enumerate(values) if not math.isfinite(x)]
        raise MessageError(f"non-finite {what} at index {bad}")
    return np.array(values, dtype=float)


def _reject_constant(name: str) -> Any:
    raise MessageError(f"bad JSON: {name} is not allowed")


def _decode(data: bytes) -> Message:
    if len(data) > _MAX_MESSAGE:
        raise MessageError(f"oversized: {len(data)} bytes, no message is longer than {_MAX_MESSAGE}")
    r = _Reader(data)
    magic, version, kind, _ = r.unpack(_HEAD, "header")
    if magic != MAGIC:
        raise MessageError(f"wrong magic {magic!r} (expected {MAGIC!r})")
    if version != VERSION:
        raise VersionError(version)
    if kind not in (KIND_STATE, KIND_COMMAND, KIND_CONTROL):
        raise MessageError(f"unknown kind {kind}")
    r.pos -= 1  # the run id length is part of the name field
    run_id = r.name("run id")
    tick, t, seq = r.unpack(_STAMP, "tick/t/seq")
    if not math.isfinite(t):
        raise MessageError(f"non-finite sim time t={t!r}")
    msg: Message
    if kind == KIND_STATE:
        body = r.floats(POSE_LEN + REFERENCE_LEN + 1, "pose/reference/budget_s")
        pose = _finite(body[:POSE_LEN], "pose")
        ref = _finite(body[POSE_LEN:-1], "reference")
        budget = float(body[-1])
        if math.isnan(budget) or budget < 0:
            raise MessageError(f"budget_s must be >= 0 (got {budget!r})")
        active = r.name("active controller name", allow_empty=True)
        (n,) = r.unpack(_U8, "applied force count")
        if n > MAX_FORCES:
            raise MessageError(f"{n} applied forces, at most {MAX_FORCES} allowed")
        applied = _finite(r.floats(n, "applied forces"), "applied forces")
        msg = StateMsg(run_id, tick, t, seq, pose, ref, budget, active, applied)
    elif kind == KIND_COMMAND:
        controller = r.name("controller name")
        (n,) = r.unpack(_U8, "force count")
        if n > MAX_FORCES:
            raise MessageError(f"{n} forces, at most {MAX_FORCES} allowed")
        forces = _finite(r.floats(n, "forces"), "forces")
        solve_ms, status, sent_ns = r.unpack(_CMD_TAIL, "solve_ms/status/sent_ns")
        if not math.isfinite(solve_ms) or solve_ms < 0:
            raise MessageError(f"solve_ms must be finite and >= 0 (got {solve_ms!r})")
        if status not in (STATUS_OK, STATUS_DEGRADED, STATUS_FAILED):
            raise MessageError(f"unknown status {status}")
        msg = CommandMsg(run_id, tick, t, seq, controller, forces, solve_ms, status, sent_ns)
    else:
        action = r.name("action")
        (n,) = r.unpack(_U32, "JSON length")
        if n > MAX_JSON:
            raise MessageError(f"oversized: JSON body of {n} bytes, at most {MAX_JSON} allowed")
        raw = data[r.take(n, "JSON body") : r.pos]
        try:
            payload = json.loads(raw.decode("utf-8"), parse_constant=_reject_constant)
        except MessageError:
            raise
        except (ValueError, RecursionError) as err:  # JSONDecodeError, UnicodeDecodeError, int-digit limit
            raise MessageError(f"bad JSON: {err}") from None
        if not isinstance(payload, dict):
            raise MessageError(f"bad JSON: payload must be an object (got {type(payload).__name__})")
        msg = ControlMsg(run_id, tick, t, seq, action, payload)
    if r.pos != len(data):
        raise MessageError(f"oversized: {len(data) - r.pos} bytes after the end of the message")
    return msg


def decode(data: bytes | bytearray | memoryview) -> Message:
    """Parse one message; raise MessageError (and nothing else) for anything that is not a valid one."""
    if isinstance(data, (bytearray, memoryview)):
        data = bytes(data)
    elif not isinstance(data, bytes):
        raise MessageError(f"expected bytes, got {type(data).__name__}")
    try:
        return _decode(data)
    except MessageError:
        raise
    except (struct.error, ValueError, OverflowError, RecursionError) as err:  # belt and braces: never leak others
        raise MessageError(f"malformed message: {err}") from None
