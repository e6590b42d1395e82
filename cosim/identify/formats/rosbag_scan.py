"""Bounds checks of MCAP and ROS 1 bag files before rosbags reads them.

Both formats are length-prefixed records; a flipped byte in a length makes a reader ask for gigabytes (Python's
``read(n)`` allocates ``n`` first) or a decompressor inflate a chunk to a declared size. Walking the record
lengths (no payload is read) and checking each against the bytes left, and each chunk's declared uncompressed
size against its compressed size, bounds what the reader can be made to allocate. sqlite3 bags are checked by
sqlite itself.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import BinaryIO

from cosim.config.errors import ConfigError

MCAP_MAGIC = b"\x89MCAP0\r\n"
ROS1_MAGIC = b"#ROSBAG V2.0\n"
_MCAP_FOOTER, _MCAP_CHUNK = 0x02, 0x06
_ROS1_CHUNK = 0x05
#: A chunk may inflate to at most this many times its stored size (plus 1 MiB): far above real ratios.
_MAX_RATIO = 256
_SLACK = 1 << 20


def _inflated_ok(stored: int, declared: int) -> bool:
    return declared <= _MAX_RATIO * stored + _SLACK


def check_mcap(path: Path) -> None:
    """Every record length within the file, every chunk's uncompressed size bounded."""
    size = path.stat().st_size
    with path.open("rb") as f:
        if f.read(8) != MCAP_MAGIC:
            raise ConfigError("not an MCAP file (magic missing)", path=path)
        offset = 8
        while True:
            head = f.read(9)
            if len(head) < 9:
                raise ConfigError(f"MCAP truncated at byte {offset}: no footer record", path=path)
            opcode, length = struct.unpack("<BQ", head)
            if length > size - offset - 9:
                raise ConfigError(f"MCAP record at byte {offset} declares {length} bytes past the end of the file",
                                  path=path)
            if opcode == _MCAP_CHUNK:
                _check_mcap_chunk(f, length, offset, path)
            if opcode == _MCAP_FOOTER:
                return
            offset += 9 + length
            f.seek(offset)


def _check_mcap_chunk(f: BinaryIO, length: int, offset: int, path: Path) -> None:
    body = f.read(min(length, 28))
    if len(body) < 28:
        raise ConfigError(f"MCAP chunk at byte {offset} too short", path=path)
    uncompressed = struct.unpack_from("<Q", body, 16)[0]
    if not _inflated_ok(length, uncompressed):
        raise ConfigError(f"MCAP chunk at byte {offset} declares {uncompressed} bytes uncompressed from {length}",
                          path=path)


def _ros1_fields(header: bytes, offset: int, path: Path) -> dict[str, bytes]:
    fields: dict[str, bytes] = {}
    pos = 0
    while pos + 4 <= len(header):
        (n,) = struct.unpack_from("<I", header, pos)
        if n > len(header) - pos - 4:
            raise ConfigError(f"ROS 1 bag record header at byte {offset} is corrupt (field length {n})", path=path)
        key, _, value = header[pos + 4: pos + 4 + n].partition(b"=")
        fields[key.decode("ascii", errors="replace")] = value
        pos += 4 + n
    return fields


def check_ros1(path: Path) -> None:
    """Every record's header and data length within the file; chunks inflate to a bounded size."""
    size = path.stat().st_size
    with path.open("rb") as f:
        if f.read(len(ROS1_MAGIC)) != ROS1_MAGIC:
            raise ConfigError("not a ROS 1 bag (magic '#ROSBAG V2.0' missing)", path=path)
        offset = len(ROS1_MAGIC)
        while offset < size:
            raw = f.read(4)
            if len(raw) < 4:
                raise ConfigError(f"ROS 1 bag truncated at byte {offset}", path=path)
            (hlen,) = struct.unpack("<I", raw)
            if hlen > size - offset - 8:
                raise ConfigError(f"ROS 1 bag record at byte {offset} declares a {hlen}-byte header past the end",
                                  path=path)
            fields = _ros1_fields(f.read(hlen), offset, path)
            (dlen,) = struct.unpack("<I", f.read(4))
            if dlen > size - offset - 8 - hlen:
                raise ConfigError(f"ROS 1 bag record at byte {offset} declares {dlen} data bytes past the end",
                                  path=path)
            op = fields.get("op", b"\0")[:1]
            if op == bytes([_ROS1_CHUNK]) and len(fields.get("size", b"")) == 4:
                (inflated,) = struct.unpack("<I", fields["size"])
                if not _inflated_ok(dlen, inflated):
                    raise ConfigError(f"ROS 1 bag chunk at byte {offset} declares {inflated} bytes from {dlen}",
                                      path=path)
            offset += 8 + hlen + dlen
            f.seek(offset)
