"""Which firmware wrote a log, told by its content (magic bytes), and the one entry point that decodes it.

A file's extension says little (a ULog renamed ``.csv`` is still a ULog; a ROS 2 bag is a directory or a bare
``.mcap`` / ``.db3``), so :func:`detect_format` looks at the first bytes. Text and CSV give ``None``: the
CSV / Parquet path of :mod:`cosim.identify.logs` reads those. The helpers here are shared by every reader:
:func:`decoding` turns whatever a third-party parser raises into one :class:`ConfigError` naming the file.
"""

from __future__ import annotations

import contextlib
import struct
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from cosim.config.errors import ConfigError
from cosim.identify.formats.streams import Signal, Streams

ULOG_MAGIC = b"ULog\x01\x12\x35"
MCAP_MAGIC = b"\x89MCAP"
SQLITE_MAGIC = b"SQLite format 3\x00"
ROS1_MAGIC = b"#ROSBAG V2.0"
PARQUET_MAGIC = b"PAR1"
DATAFLASH_FMT = b"\xa3\x95\x80"
CRAZYFLIE_MAGIC = 0xBC


def _bag_directory_format(path: Path) -> str | None:
    """A ROS 2 bag directory: its metadata.yaml names the storage; else the files in it do."""
    meta = path / "metadata.yaml"
    if meta.is_file():
        text = meta.read_text(errors="replace")[:65536]
        if "storage_identifier: mcap" in text:
            return "ros2-mcap"
        if "storage_identifier: sqlite3" in text:
            return "ros2-sqlite3"
    for child in sorted(path.iterdir()):
        if child.is_file():
            kind = _file_format(child)
            if kind in ("ros2-mcap", "ros2-sqlite3"):
                return kind
    return None


def _crazyflie_header(head: bytes) -> bool:
    """0xBC, version 1 or 2, a plausible event-type count and a printable first event name."""
    if len(head) < 8 or head[0] != CRAZYFLIE_MAGIC:
        return False
    version, n_types = struct.unpack_from("<HH", head, 1)
    if version not in (1, 2) or not 1 <= n_types <= 1024:
        return False
    name = head[7:].split(b"\0", 1)[0]
    return len(name) > 0 and all(32 < c < 127 for c in name)


def _file_format(path: Path) -> str | None:
    with path.open("rb") as f:
        head = f.read(64)
    if head.startswith(ULOG_MAGIC):
        return "px4-ulog"
    if head.startswith(MCAP_MAGIC):
        return "ros2-mcap"
    if head.startswith(SQLITE_MAGIC):
        return "ros2-sqlite3"
    if head.startswith(ROS1_MAGIC):
        return "ros1-bag"
    if head.startswith(PARQUET_MAGIC):
        return "parquet"
    if head.startswith(DATAFLASH_FMT):
        return "ardupilot-dataflash"
    if _crazyflie_header(head):
        return "crazyflie-usd"
    return None


def detect_format(path: str | Path) -> str | None:
    """The log's format by content: ``"px4-ulog"``, ``"ardupilot-dataflash"``, ``"ros2-mcap"``,
    ``"ros2-sqlite3"``, ``"ros1-bag"``, ``"crazyflie-usd"``, ``"parquet"``; ``None`` for text / CSV / unknown."""
    p = Path(path)
    try:
        if p.is_dir():
            return _bag_directory_format(p)
        if p.name == "metadata.yaml":
            return _bag_directory_format(p.parent)
        return _file_format(p)
    except OSError as err:
        raise ConfigError(f"cannot read the log: {err.strerror or err}", path=p) from None


NATIVE = ("px4-ulog", "ardupilot-dataflash", "ros2-mcap", "ros2-sqlite3", "ros1-bag", "crazyflie-usd")


def _reader(kind: str) -> Callable[[Path], Streams]:
    """The reader of one format, imported only when that format is read (each pulls its own library)."""
    if kind == "px4-ulog":
        from cosim.identify.formats.ulog import read_ulog

        return read_ulog
    if kind == "ardupilot-dataflash":
        from cosim.identify.formats.dataflash import read_dataflash

        return read_dataflash
    if kind == "crazyflie-usd":
        from cosim.identify.formats.crazyflie_usd import read_crazyflie_usd

        return read_crazyflie_usd
    from cosim.identify.formats.rosbag import read_bag

    return read_bag


def read_streams(path: str | Path) -> Streams:
    """Decode a native log into :class:`Streams`; a CSV / Parquet / unknown file is a ConfigError here."""
    p = Path(path)
    if not p.exists():
        raise ConfigError("no such log file or bag directory", path=p)
    kind = detect_format(p)
    if kind not in NATIVE:
        what = "a Parquet table" if kind == "parquet" else "not a recognised native log (by its first bytes)"
        raise ConfigError(f"{what}: native formats are {', '.join(NATIVE)}; CSV / Parquet logs take a map file",
                          path=p)
    return _reader(kind)(p)


@contextlib.contextmanager
def decoding(path: Path, what: str) -> Iterator[None]:
    """Run a parser; anything it raises (struct, index, unicode, its own errors) becomes one ConfigError."""
    try:
        yield
    except ConfigError:
        raise
    except MemoryError:
        raise ConfigError(f"{what}: the file declares more data than fits in memory", path=path) from None
    except Exception as err:  # third-party parsers raise anything on corrupt input
        detail = str(err).splitlines()[0][:200] if str(err) else ""
        raise ConfigError(f"{what}: corrupt or truncated ({type(err).__name__}: {detail})", path=path) from None


class NullWriter:
    """A text sink for parsers that print warnings per bad byte (DFReader, pyulog): silenced, never stored."""

    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        return None


def quiet() -> contextlib.ExitStack:
    """Silence stdout and stderr prints of a parser."""
    stack = contextlib.ExitStack()
    stack.enter_context(contextlib.redirect_stdout(NullWriter()))
    stack.enter_context(contextlib.redirect_stderr(NullWriter()))
    return stack


def signal(t: np.ndarray, values: np.ndarray, source: str, unit: str) -> Signal:
    """A :class:`Signal` with float64 ``t`` (N,) and ``values`` (N, k)."""
    tt = np.asarray(t, dtype=np.float64).reshape(-1)
    vv = np.asarray(values, dtype=np.float64)
    if vv.ndim == 1:
        vv = vv.reshape(-1, 1)
    if vv.shape[0] != tt.shape[0]:
        raise ValueError(f"{source}: {tt.shape[0]} stamps but {vv.shape[0]} rows")
    return Signal(t=tt, values=vv, source=source, unit=unit)


def euler_to_quaternion(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(N, 4) w, x, y, z of R = Rz(yaw) Ry(pitch) Rx(roll), angles in rad."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=1)


def require_pose(streams_signals: dict[str, Signal], path: Path, looked_for: str) -> None:
    """A log without position and without attitude identifies nothing: refuse it here."""
    if "position" not in streams_signals and "attitude" not in streams_signals:
        raise ConfigError(f"no pose in the log: neither position nor attitude found (looked for {looked_for})",
                          path=path, field="position")
