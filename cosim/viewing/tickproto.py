"""Every tick column as one typed protobuf message per tick (``cosim.Tick``), encoded a row group at a time.

A channel per column would be ~100 log calls a tick (seconds per simulated minute in Python); one message with
a field per column is one call, and Foxglove's plot paths read it as ``/ticks.pz``. Every field of the message
has a fixed width on the wire except the strings, so a row group is encoded at once with numpy: a template row
of field tags, the columns' little-endian bytes copied into their slots, the strings (a handful of distinct
controller names) appended per row. Types: float64 -> ``double``, int64 -> ``sfixed64``, bool -> ``bool``,
string -> ``string``; field numbers follow the column order (1, 2, ...). Units ride in the channel metadata.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from google.protobuf import descriptor_pb2

MESSAGE = "cosim.Tick"
_FIXED = {"double": (1, 8, "<f8"), "sfixed64": (1, 8, "<i8"), "bool": (0, 1, "u1")}  # wire type, width, dtype
_PROTO_TYPES = {"double": descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
                "sfixed64": descriptor_pb2.FieldDescriptorProto.TYPE_SFIXED64,
                "bool": descriptor_pb2.FieldDescriptorProto.TYPE_BOOL,
                "string": descriptor_pb2.FieldDescriptorProto.TYPE_STRING}


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def proto_type(kind: str) -> str:
    """The protobuf type of a column of numpy/Arrow kind ``kind`` ("f", "i", "b" or "O"/"U" for strings)."""
    return {"f": "double", "i": "sfixed64", "u": "sfixed64", "b": "bool"}.get(kind, "string")


def file_descriptor_set(columns: Sequence[tuple[str, str]]) -> bytes:
    """The serialized FileDescriptorSet of ``cosim.Tick`` with one field per (name, protobuf type)."""
    fd = descriptor_pb2.FileDescriptorProto(name="cosim/tick.proto", package="cosim", syntax="proto3")
    msg = fd.message_type.add(name="Tick")
    for number, (name, kind) in enumerate(columns, start=1):
        msg.field.add(name=name, number=number, type=_PROTO_TYPES[kind],
                      label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
    return descriptor_pb2.FileDescriptorSet(file=[fd]).SerializeToString()


class TickEncoder:
    """Encodes rows of the given columns as ``cosim.Tick`` messages (proto3 wire format)."""

    def __init__(self, columns: Sequence[tuple[str, str]]) -> None:
        self.columns = list(columns)
        template = bytearray()
        self.slots: list[tuple[str, int, int, str]] = []  # name, offset, width, dtype
        self.strings: list[tuple[str, bytes]] = []  # name, tag
        for number, (name, kind) in enumerate(self.columns, start=1):
            if kind == "string":
                self.strings.append((name, _varint(number << 3 | 2)))
                continue
            wire, width, dtype = _FIXED[kind]
            template += _varint(number << 3 | wire)
            self.slots.append((name, len(template), width, dtype))
            template += bytes(width)
        self.template = np.frombuffer(bytes(template), dtype=np.uint8)
        self._suffix: dict[tuple[str, Any], bytes] = {}

    def _string_field(self, name: str, tag: bytes, value: Any) -> bytes:
        key = (name, value)
        found = self._suffix.get(key)
        if found is None:
            raw = b"" if value is None else str(value).encode("utf-8")
            found = self._suffix[key] = tag + _varint(len(raw)) + raw if raw else b""
        return found

    def encode(self, cols: dict[str, np.ndarray], rows: int) -> list[bytes]:
        """One message per row of ``cols`` (every column of the encoder, ``rows`` long)."""
        width = self.template.size
        block = np.empty((rows, width), dtype=np.uint8)
        block[:] = self.template
        for name, offset, size, dtype in self.slots:
            values = np.ascontiguousarray(np.asarray(cols[name]).astype(dtype, copy=False))
            block[:, offset : offset + size] = values.view(np.uint8).reshape(rows, size)
        blob = block.tobytes()
        fixed = [blob[i * width : (i + 1) * width] for i in range(rows)]
        for name, tag in self.strings:
            column = cols[name]
            fixed = [m + self._string_field(name, tag, v) for m, v in zip(fixed, column)]
        return fixed
