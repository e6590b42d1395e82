"""The one place a run becomes Foxglove messages, for the MCAP recording and the live server alike.

:class:`RunViews` owns a set of channels in one ``foxglove.Context`` (an MCAP writer or a WebSocket server is
the sink) and is fed the run's ticks in blocks of columns (ticks.parquet's names) and its events (events.jsonl's
records). Every tick goes out on ``/ticks`` (:mod:`cosim.viewing.tickproto`); what a viewer watches goes out
at ``rate_hz`` (50 Hz: a 3D view and a plot need no more), the solve times as the maximum over the ticks since
the last message so that no spike falls between two. Topics, schemas and units: docs/viewing.md.

Times: a message's log time and stamp are the run's start (``started_utc``) plus the simulated time t, so a
recording made from a finished run and one made while it flew carry the same times.
"""

from __future__ import annotations

import calendar
import json
import math
import time
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import FrameTransformChannel, LogChannel, SceneUpdateChannel
from foxglove.messages import FrameTransform, Log, LogLevel, Quaternion, Timestamp, Vector3

from cosim.viewing.scene import Scene
from cosim.viewing.tickproto import MESSAGE, TickEncoder, file_descriptor_set

RATE_HZ = 50.0
SCENE_EVERY_S = 1.0  # the static scene again, for a viewer that connects (or seeks) later
BURST_GAP_S = 0.1  # overruns closer than this form one burst
_ERRORS = frozenset({"error", "io_error", "diverged", "controller_lost", "controller_unresponsive", "no_controller"})
_WARNINGS = frozenset({"overrun", "late_command", "invalid_command", "master_lag", "swap_rejected", "interrupted"})


def _number(desc: str) -> dict[str, str]:
    return {"type": "number", "description": desc}


def plot_schemas(controllers: list[str], n_rotors: int) -> dict[str, dict[str, Any]]:
    """The JSON schemas of the plotted topics (units in each field's description)."""
    timing = {"deadline_ms": _number("the deadline, ms"),
              "solve_ms": {"type": "object", "description": "each controller's largest solve time since the "
                           "last message, ms", "properties": {c: _number("ms") for c in controllers}},
              "active": {"type": "string", "description": "the controller whose command is applied"},
              "overruns": {"type": "integer", "description": "ticks so far whose command missed the deadline"},
              "missed_cycles": {"type": "integer", "description": "periods missed so far by late commands"}}
    return {
        "/error_mm": {"x": _number("true - reference, world x, mm"), "y": _number("world y, mm"),
                      "z": _number("world z, mm"), "norm": _number("|true - reference|, mm")},
        "/attitude_deg": {"roll": _number("deg"), "pitch": _number("deg"), "yaw": _number("deg"),
                          "ref_yaw": _number("reference yaw, deg")},
        "/rotor_forces": {f"f{i}": _number(f"rotor {i} applied force, N") for i in range(1, n_rotors + 1)},
        "/timing": timing,
    }


def _json_schema(topic: str, properties: dict[str, Any]) -> foxglove.Schema:
    """A named JSON schema (``cosim.error_mm`` for ``/error_mm``): the SDK would otherwise name it at random."""
    name = "cosim." + topic.strip("/").replace("/", ".")
    data = json.dumps({"title": name, "type": "object", "properties": properties}, sort_keys=True).encode()
    return foxglove.Schema(name=name, encoding="jsonschema", data=data)


def start_ns(manifest: dict[str, Any]) -> int:
    """The run's start as Unix ns (``started_utc``; 0 for a manifest without one)."""
    started = manifest.get("started_utc")
    try:
        return calendar.timegm(time.strptime(str(started), "%Y-%m-%dT%H:%M:%SZ")) * 10**9
    except ValueError:
        return 0


def _stamp(ns: int) -> Timestamp:
    return Timestamp(sec=ns // 10**9, nsec=ns % 10**9)


def _attitude(qw: np.ndarray, qx: np.ndarray, qy: np.ndarray, qz: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (deg) of body -> world quaternions, R = Rz(yaw) Ry(pitch) Rx(roll)."""
    roll = np.arctan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    pitch = np.arcsin(np.clip(2 * (qw * qy - qz * qx), -1.0, 1.0))
    yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    return np.degrees(np.stack([roll, pitch, yaw], axis=1))


class RunViews:
    """The channels of one run in ``context``; feed :meth:`rows` and :meth:`event`, then :meth:`finish`."""

    def __init__(self, context: foxglove.Context, manifest: dict[str, Any], columns: list[tuple[str, str]],
                 units: dict[str, str], rate_hz: float = RATE_HZ) -> None:
        scenario = manifest.get("scenario") or {}
        self.period = float(manifest.get("period_s") or 0.004)
        self.deadline_ms = float(manifest.get("deadline_s") or self.period) * 1e3
        self.step = max(1, round(1.0 / (rate_hz * self.period)))
        self.scene_step = max(1, round(SCENE_EVERY_S / self.period))
        self.base_ns = start_ns(manifest)
        self.controllers = [c["name"] for c in (manifest.get("controllers") or {}).get("all", [])]
        self.n = len((scenario.get("vehicle_model") or {}).get("rotors") or []) or \
            sum(1 for c, _ in columns if c[:1] == "f" and c[1:].isdigit())
        self.scene = Scene(scenario)
        self.encoder = TickEncoder(columns)
        self.tf_body = FrameTransformChannel("/tf/body", context=context)
        self.tf_ref = FrameTransformChannel("/tf/reference", context=context)
        self.scene_ch = SceneUpdateChannel("/scene", context=context)
        self.forces_ch = SceneUpdateChannel("/scene/rotor_forces", context=context)
        self.events_ch = LogChannel("/events", context=context)
        self.bursts_ch = LogChannel("/events/overrun_bursts", context=context)
        self.plots = {topic: foxglove.Channel(topic, schema=_json_schema(topic, props), message_encoding="json",
                                              context=context)
                      for topic, props in plot_schemas(self.controllers, self.n).items()}
        schema = foxglove.Schema(name=MESSAGE, encoding="protobuf", data=file_descriptor_set(columns))
        self.ticks_ch = foxglove.Channel("/ticks", schema=schema, message_encoding="protobuf", context=context,
                                         metadata={"units": json.dumps({c: units.get(c, "") for c, _ in columns})})
        self.overruns = 0
        self.missed_cycles = 0
        self._solve_carry = {c: math.nan for c in self.controllers}
        self._burst: list[dict[str, Any]] = []

    def topics(self) -> set[str]:
        """Every topic of the run."""
        typed: list[Any] = [self.tf_body, self.tf_ref, self.scene_ch, self.forces_ch, self.events_ch, self.bursts_ch]
        return {ch.topic() for ch in [*typed, self.ticks_ch, *self.plots.values()]}

    def ns(self, t: float) -> int:
        return self.base_ns + round(t * 1e9)

    # --- ticks ----------------------------------------------------------------------------------------------
    def rows(self, cols: dict[str, np.ndarray]) -> None:
        """A block of consecutive ticks (every column of the ``columns`` given at construction)."""
        t, tick = np.asarray(cols["t"], dtype=float), np.asarray(cols["tick"])
        rows = len(t)
        if rows == 0:
            return
        if self._burst and t[0] > self._burst[-1]["t"] + BURST_GAP_S:
            self._flush_burst()
        stamps = [self.ns(x) for x in t.tolist()]
        for ns, msg in zip(stamps, self.encoder.encode(cols, rows)):
            self.ticks_ch.log(msg, log_time=ns)
        emit = np.flatnonzero(tick % self.step == 0)
        solve = self._window_max(cols, emit, rows)
        overrun = np.cumsum(np.asarray(cols["overrun"], dtype=np.int64)) + self.overruns
        self.overruns = int(overrun[-1])
        if emit.size:
            self._views(cols, emit, [stamps[i] for i in emit], solve, overrun)
        for i in np.flatnonzero(tick % self.scene_step == 0):
            self.scene_ch.log(self.scene.static(_stamp(stamps[i])), log_time=stamps[i])

    def _window_max(self, cols: dict[str, np.ndarray], emit: np.ndarray, rows: int) -> dict[str, np.ndarray]:
        """Each controller's largest solve time over the ticks since the previous emitted one (NaN: none)."""
        out = {}
        starts = np.concatenate([[0], emit + 1])
        starts = starts[starts < rows]
        for c in self.controllers:
            name = f"{c}__solve_ms"
            if name not in cols:
                continue
            seg = np.fmax.reduceat(np.asarray(cols[name], dtype=float), starts)
            if emit.size == 0:
                self._solve_carry[c] = float(np.fmax(self._solve_carry[c], seg[0]))
                out[c] = seg[:0]
                continue
            vals = seg[: emit.size].copy()
            vals[0] = np.fmax(vals[0], self._solve_carry[c])
            self._solve_carry[c] = float(seg[emit.size]) if starts.size > emit.size else math.nan
            out[c] = vals
        return out

    def _views(self, cols: dict[str, np.ndarray], emit: np.ndarray, stamps: list[int],
               solve: dict[str, np.ndarray], overrun: np.ndarray) -> None:
        def at(name: str) -> np.ndarray:
            return np.asarray(cols[name], dtype=float)[emit]

        true = np.stack([at(f"true_{c}") for c in ("px", "py", "pz", "qw", "qx", "qy", "qz")], axis=1)
        ref = np.stack([at(c) for c in ("ref_px", "ref_py", "ref_pz", "ref_yaw")], axis=1)
        forces = np.stack([at(f"f{i}") for i in range(1, self.n + 1)], axis=1)
        att = _attitude(true[:, 3], true[:, 4], true[:, 5], true[:, 6])
        err = (true[:, :3] - ref[:, :3]) * 1e3
        active = np.asarray(cols["active"], dtype=object)[emit]
        for j, ns in enumerate(stamps):
            stamp = _stamp(ns)
            p, q, r = true[j], true[j, 3:7], ref[j]
            self.tf_body.log(FrameTransform(timestamp=stamp, parent_frame_id="world", child_frame_id="body",
                                            translation=Vector3(x=p[0], y=p[1], z=p[2]),
                                            rotation=Quaternion(x=q[1], y=q[2], z=q[3], w=q[0])), log_time=ns)
            half = 0.5 * r[3] if math.isfinite(r[3]) else 0.0
            self.tf_ref.log(FrameTransform(timestamp=stamp, parent_frame_id="world", child_frame_id="reference",
                                           translation=Vector3(x=r[0], y=r[1], z=r[2]),
                                           rotation=Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))),
                            log_time=ns)
            self.forces_ch.log(self.scene.forces(stamp, forces[j].tolist()), log_time=ns)
            e = err[j].tolist()
            self._plot("/error_mm", {"x": e[0], "y": e[1], "z": e[2], "norm": math.sqrt(sum(v * v for v in e))}, ns)
            a = att[j].tolist()
            self._plot("/attitude_deg", {"roll": a[0], "pitch": a[1], "yaw": a[2], "ref_yaw": math.degrees(r[3])}, ns)
            self._plot("/rotor_forces", {f"f{i + 1}": v for i, v in enumerate(forces[j].tolist())}, ns)
            self._plot("/timing", {"deadline_ms": self.deadline_ms, "active": str(active[j] or ""),
                                   "solve_ms": {c: float(v[j]) for c, v in solve.items()},
                                   "overruns": int(overrun[emit[j]]), "missed_cycles": self.missed_cycles}, ns)

    def _plot(self, topic: str, values: dict[str, Any], ns: int) -> None:
        """JSON has no NaN: a value that is not finite is left out (a gap in the plot)."""
        clean = {k: v for k, v in values.items() if not isinstance(v, float) or math.isfinite(v)}
        solve = clean.get("solve_ms")
        if isinstance(solve, dict):
            clean["solve_ms"] = {k: v for k, v in solve.items() if math.isfinite(v)}
        self.plots[topic].log(clean, log_time=ns)

    # --- events ---------------------------------------------------------------------------------------------
    def event_time(self, record: dict[str, Any]) -> float:
        t = record.get("t")
        if isinstance(t, (int, float)) and math.isfinite(t):
            return float(t)
        tick = record.get("tick")
        return float(tick) * self.period if isinstance(tick, int) else 0.0

    def log_record(self, record: dict[str, Any]) -> None:
        """One events.jsonl record as a Log (name: its kind; message: its fields as JSON)."""
        kind = str(record.get("event", ""))
        t = self.event_time(record)
        ns = self.ns(t)
        level = LogLevel.Error if kind in _ERRORS or (kind == "swap" and record.get("source") == "failover") \
            else LogLevel.Warning if kind in _WARNINGS else LogLevel.Info
        fields = {k: v for k, v in record.items() if k != "event"}
        self.events_ch.log(Log(timestamp=_stamp(ns), level=level, name=kind,
                               message=json.dumps(fields, separators=(",", ":"))), log_time=ns)
        if kind == "late_command":
            self.missed_cycles += int(record.get("missed_cycles") or 0)
        if kind == "overrun":
            if self._burst and t > self._burst[-1]["t"] + BURST_GAP_S:
                self._flush_burst()
            self._burst.append({"t": t, "controller": record.get("controller"),
                                "lateness_ms": record.get("lateness_ms")})

    def _flush_burst(self) -> None:
        burst, self._burst = self._burst, []
        t0, t1 = burst[0]["t"], burst[-1]["t"]
        late = [b["lateness_ms"] for b in burst if isinstance(b["lateness_ms"], (int, float))]
        who = sorted({str(b["controller"]) for b in burst})
        text = (f"{len(burst)} overruns in {t0:.3f}-{t1:.3f} s ({', '.join(who)})"
                + (f", lateness up to {max(late):.2f} ms" if late else ""))
        ns = self.ns(t0)
        self.bursts_ch.log(Log(timestamp=_stamp(ns), level=LogLevel.Warning, name="overrun_burst", message=text),
                           log_time=ns)

    def finish(self) -> None:
        if self._burst:
            self._flush_burst()
