"""Fuzzing (hypothesis) of every binary log reader: truncation at every offset class, flipped bytes, huge
declared sizes. Whatever the bytes, a reader returns :class:`Streams` or raises one ConfigError naming the
file: never another exception, never more than a bounded amount of memory (tracemalloc's peak) or time.

Base files are small real files from tests/log_writers (1 s at 40 Hz), so each example decodes in milliseconds.
"""

from __future__ import annotations

import struct
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.config.errors import ConfigError
from cosim.identify.formats.crazyflie_usd import read_crazyflie_usd
from cosim.identify.formats.dataflash import read_dataflash
from cosim.identify.formats.rosbag import read_bag
from cosim.identify.formats.streams import Streams
from cosim.identify.formats.ulog import read_ulog
from tests.log_writers.common import ARDUPILOT_QUAD_X, CRAZYFLIE_QUAD_X, PX4_QUAD_X, Airframe, ThrustCurve
from tests.log_writers.crazyflie_usd import write_crazyflie_usd
from tests.log_writers.dataflash import write_dataflash
from tests.log_writers.rosbag import write_bag
from tests.log_writers.sample import sample_flight
from tests.log_writers.ulog import write_ulog

FUZZ = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow],
                database=None)
MAX_SECONDS = 10.0  # CPU seconds under tracemalloc (which slows Python several times): a hang check
MAX_PEAK = 64 << 20  # bytes traced at peak: the base files are < 150 kB
HUGE = (0xFF, 0xFFFF, 0x7FFFFFFF, 0xFFFFFFFF, 1 << 40, (1 << 64) - 1)


def _ulog_lengths(data: bytes) -> list[tuple[int, int]]:
    """(offset, width) of every message's uint16 size, walking the messages."""
    out, pos = [], 16
    while pos + 3 <= len(data):
        out.append((pos, 2))
        pos += 3 + struct.unpack_from("<H", data, pos)[0]
    return out


def _dataflash_lengths(data: bytes) -> list[tuple[int, int]]:
    """The Length byte of every FMT message (0xA3 0x95 0x80 Type Length ...)."""
    out, pos = [], data.find(b"\xa3\x95\x80")
    while pos >= 0:
        out.append((pos + 4, 1))
        pos = data.find(b"\xa3\x95\x80", pos + 1)
    return out


def _mcap_lengths(data: bytes) -> list[tuple[int, int]]:
    out, pos = [], 8
    while pos + 9 <= len(data):
        out.append((pos + 1, 8))
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x02:
            break
        pos += 9 + length
    return out


def _ros1_lengths(data: bytes) -> list[tuple[int, int]]:
    out, pos = [], 13
    while pos + 8 <= len(data):
        (hlen,) = struct.unpack_from("<I", data, pos)
        (dlen,) = struct.unpack_from("<I", data, pos + 4 + hlen)
        out += [(pos, 4), (pos + 4 + hlen, 4)]
        pos += 8 + hlen + dlen
    return out


def _usd_lengths(data: bytes) -> list[tuple[int, int]]:
    """Version, event-type count, the event id and the variable count (after the first name)."""
    name_end = data.index(b"\0", 7)
    return [(1, 2), (3, 2), (5, 2), (name_end + 1, 2)]


def _sqlite_lengths(data: bytes) -> list[tuple[int, int]]:
    """Page size, database size in pages, first freelist page, schema cookie (sqlite's header)."""
    return [(16, 2), (28, 4), (32, 4), (40, 4)]


class Case:
    """One reader, its base file and where that file's sections and length fields lie."""

    def __init__(self, name: str, path: Path, reader: Callable[[Path], Streams],
                 lengths: Callable[[bytes], list[tuple[int, int]]], data_start: int) -> None:
        self.name, self.path, self.reader = name, path, reader
        self.data = path.read_bytes()
        self.lengths = lengths(self.data)
        n = len(self.data)
        self.classes = [(0, min(32, n - 1)), (min(32, n - 1), max(data_start, 33)), (data_start, n - 1),
                        (max(0, n - 64), n - 1)]


@pytest.fixture(scope="module")
def cases(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Case]:
    root = tmp_path_factory.mktemp("fuzz")
    df = sample_flight(seconds=1.0, rate=40.0)
    curve = ThrustCurve(f_max=0.16, expo=0.3, spin_min=0.1, spin_max=0.95)
    ulog = write_ulog(df, root / "f.ulg", Airframe(PX4_QUAD_X, curve))
    flash = write_dataflash(df, root / "f.bin", Airframe(ARDUPILOT_QUAD_X, curve))
    usd = write_crazyflie_usd(df, root / "log1", Airframe(CRAZYFLIE_QUAD_X, curve))
    mcap = next(write_bag(df, root / "m", Airframe(PX4_QUAD_X, curve), fmt="ros2-mcap").glob("*.mcap"))
    db3 = next(write_bag(df, root / "s", Airframe(PX4_QUAD_X, curve), fmt="ros2-sqlite3").glob("*.db3"))
    ros1 = write_bag(df, root / "r.bag", Airframe(PX4_QUAD_X, curve), fmt="ros1")
    u = ulog.read_bytes()
    first_data = next(p for p, _w in _ulog_lengths(u) if u[p + 2] in b"AD")
    return {c.name: c for c in [
        Case("ulog", ulog, read_ulog, _ulog_lengths, first_data),
        Case("dataflash", flash, read_dataflash, _dataflash_lengths, flash.read_bytes().find(b"\xa3\x95\x41")),
        Case("crazyflie", usd, read_crazyflie_usd, _usd_lengths, usd.read_bytes().find(b"\xff\xff", 7) + 2),
        Case("mcap", mcap, read_bag, _mcap_lengths, 200),
        Case("sqlite3", db3, read_bag, _sqlite_lengths, 4096),
        Case("ros1", ros1, read_bag, _ros1_lengths, 4109),
    ]}


NAMES = ["ulog", "dataflash", "crazyflie", "mcap", "sqlite3", "ros1"]


def _outcome(case: Case, data: bytes, out: Path) -> None:
    """Only Streams or a one-line ConfigError naming the file, in bounded time and memory."""
    out.write_bytes(data)
    tracemalloc.start()
    start = time.process_time()  # CPU time: a busy machine's load does not count
    try:
        result = case.reader(out)
        assert isinstance(result, Streams)
    except ConfigError as err:
        assert err.path is not None and err.path.name == out.name
        assert "\n" not in str(err)
    finally:
        elapsed = time.process_time() - start
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert elapsed < MAX_SECONDS, f"{case.name}: {elapsed:.1f} s"
    assert peak < MAX_PEAK, f"{case.name}: {peak / 2**20:.0f} MiB at peak"


def _target(case: Case, tmp: Path) -> Path:
    return tmp / ("fuzzed" + case.path.suffix)


@pytest.mark.parametrize("name", NAMES)
def test_truncated_everywhere(cases: dict[str, Case], name: str, tmp_path_factory: pytest.TempPathFactory) -> None:
    case, tmp = cases[name], tmp_path_factory.mktemp(f"cut_{name}")

    @FUZZ
    @given(st.sampled_from(case.classes).flatmap(lambda r: st.integers(r[0], r[1])))
    def run(cut: int) -> None:
        _outcome(case, case.data[:cut], _target(case, tmp))

    run()


@pytest.mark.parametrize("name", NAMES)
def test_flipped_bytes(cases: dict[str, Case], name: str, tmp_path_factory: pytest.TempPathFactory) -> None:
    case, tmp = cases[name], tmp_path_factory.mktemp(f"flip_{name}")
    where = st.sampled_from(case.classes).flatmap(lambda r: st.integers(r[0], r[1]))

    @FUZZ
    @given(st.lists(st.tuples(where, st.integers(1, 255)), min_size=1, max_size=8))
    def run(flips: list[tuple[int, int]]) -> None:
        data = bytearray(case.data)
        for pos, mask in flips:
            data[pos] ^= mask
        _outcome(case, bytes(data), _target(case, tmp))

    run()


@pytest.mark.parametrize("name", NAMES)
def test_huge_declared_sizes(cases: dict[str, Case], name: str, tmp_path_factory: pytest.TempPathFactory) -> None:
    case, tmp = cases[name], tmp_path_factory.mktemp(f"huge_{name}")

    @FUZZ
    @given(st.sampled_from(case.lengths), st.sampled_from(HUGE))
    def run(field: tuple[int, int], value: int) -> None:
        pos, width = field
        data = bytearray(case.data)
        data[pos: pos + width] = (value & ((1 << (8 * width)) - 1)).to_bytes(width, "little")
        _outcome(case, bytes(data), _target(case, tmp))

    run()
