"""A native reader's :class:`Streams` + the declared vehicle -> a :class:`~cosim.identify.logs.FlightLog`.

In order: frames to ENU / FLU (:mod:`.frames`); each signal's stamps cleaned (:mod:`.align`); rotor forces on the
command's own clock through the vehicle file's motor model (:mod:`cosim.config.motor`: per-rotor commands in the
firmware's numbering, mapped to ours by :mod:`.presets`, or a commanded wrench through the allocation); the
numbering checked against the logged torque set-points where there are some (:mod:`.numbering`); everything
brought onto one base clock (the fastest of position, attitude and rates, within the span all required signals
cover); gaps reported. Every choice is one line of the log's ``provenance``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from cosim.config.errors import ConfigError
from cosim.config.motor import MotorModel, hover_check, resolve_motor, rotor_forces, wrench_forces
from cosim.config.vehicle import STANDARD_GRAVITY, Vehicle
from cosim.identify.formats.align import Method, base_clock, clean, find_gaps, merge, rate_hz, resample
from cosim.identify.formats.frames import to_enu_flu
from cosim.identify.formats.numbering import check_numbering
from cosim.identify.formats.presets import motor_mapping
from cosim.identify.formats.streams import Signal, Streams
from cosim.identify.logs import MIN_SAMPLES, FlightLog

POSE = ("position", "attitude", "rates")
METHODS: dict[str, Method] = {"position": "linear", "velocity": "linear", "attitude": "nlerp", "rates": "linear",
                              "motors": "hold", "collective_thrust": "hold", "body_torque": "hold",
                              "battery_voltage": "hold", "landed": "hold"}
#: Below this share of the weight in total rotor force the vehicle is not flying (no numbering evidence).
_FLYING_THRUST = 0.25
_MIN_CHECK_SAMPLES = 20
#: Landed time kept either side of the flight when the leading and trailing landed stretches are cropped.
LANDED_MARGIN_S = 0.5
#: Height above its landed height below which a vehicle the firmware no longer calls landed is still on the ground.
GROUND_MARGIN_M = 0.05


@dataclasses.dataclass
class _Forces:
    """Rotor forces (our numbering, N) on the command's own clock, and what was said about them."""

    signal: Signal
    lines: list[str]
    warnings: list[str]


def _motor_model(streams: Streams, vehicle: Vehicle, vehicle_path: str | Path | None) -> MotorModel:
    """The vehicle file's model; a log with only a commanded wrench (no per-rotor outputs) is mixed through the
    allocation whatever per-rotor model the file declares (that model is for logs with per-rotor commands)."""
    motors = streams.signals.get("motors")
    if motors is None and streams.has("collective_thrust") and streams.has("body_torque"):
        return MotorModel(kind="wrench")
    if vehicle.motor is not None:
        return vehicle.motor
    if motors is not None and motors.unit == "N":
        return MotorModel(kind="force")
    unit = motors.unit if motors is not None else "none logged"
    raise ConfigError(f"the log's motor outputs are {unit!r}: the vehicle file needs a [motor] table saying how "
                      "they become rotor forces (kind = px4, ardupilot, polynomial, kf_omega2, force or wrench)",
                      path=vehicle_path, field="motor")


def _require(streams: Streams, names: tuple[str, ...]) -> None:
    for name in names:
        if not streams.has(name):
            have = ", ".join(sorted(streams.signals)) or "nothing usable"
            raise ConfigError(f"no {name} signal in the log (found: {have})", path=streams.path, field=name)


def _clipping_line(t: np.ndarray, clipped: np.ndarray, limits: tuple[float, float]) -> str:
    rows = clipped.any(axis=1)
    if not rows.any():
        return f"clipping: none (force limits {limits[0]:g}-{limits[1]:g} N)"
    idx = np.flatnonzero(rows)
    breaks = np.flatnonzero(np.diff(idx) > 1)
    joined = [(float(t[a]), float(t[b])) for a, b in zip(idx[np.r_[0, breaks + 1]], idx[np.r_[breaks, len(idx) - 1]])]
    shown = ", ".join(f"{a:.2f}" if a == b else f"{a:.2f}-{b:.2f}" for a, b in joined[:6])
    rotors = ", ".join(str(i + 1) for i in np.flatnonzero(clipped.any(axis=0)))
    return (f"clipping: {int(rows.sum())} of {len(t)} samples ({rows.mean():.1%}) clipped to the force limits "
            f"{limits[0]:g}-{limits[1]:g} N, rotor(s) {rotors}, at t = {shown}{' ...' if len(joined) > 6 else ''} s")


def _wrench(signals: dict[str, Signal], vehicle: Vehicle) -> _Forces:
    thrust = signals["collective_thrust"]
    torque = resample(signals["body_torque"], thrust.t, "hold")
    forces, clipped = wrench_forces(vehicle.allocation_matrix, thrust.values[:, 0], torque, vehicle.force_limits)
    lines = [f"motor model: wrench ({thrust.source} + {signals['body_torque'].source} through the vehicle's "
             "allocation, pseudo-inverse over the rank its rotors give; numbering check: not applicable, the "
             "forces come from the logged torques)", _clipping_line(thrust.t, clipped, vehicle.force_limits)]
    return _Forces(Signal(thrust.t, forces, "wrench", "N"), lines, [])


def _per_rotor(streams: Streams, signals: dict[str, Signal], vehicle: Vehicle, model: MotorModel,
               vehicle_path: str | Path | None) -> _Forces:
    motors = signals["motors"]
    mapping = motor_mapping(streams, vehicle, vehicle_path)
    if max(mapping.order) > motors.values.shape[1]:
        raise ConfigError(f"the log has {motors.values.shape[1]} motor output(s) ({motors.source}) but the motor "
                          f"order names motor {max(mapping.order)}", path=streams.path, field="motors")
    resolved = resolve_motor(model, motors.unit, streams.firmware, streams.parameters, vehicle_path)
    volts = signals.get("battery_voltage")
    voltage = resample(volts, motors.t, "hold")[:, 0] if volts is not None else None
    if model.kind == "polynomial" and voltage is None and any(j > 0 for j in _voltage_powers(resolved.values)):
        raise ConfigError("the motor polynomial needs the battery voltage, which the log does not hold",
                          path=vehicle_path, field="motor.coefficients")
    forces = rotor_forces(resolved, motors.values[:, [m - 1 for m in mapping.order]], voltage)
    weight = vehicle.mass * STANDARD_GRAVITY
    warnings = list(mapping.warnings) + hover_check(resolved, vehicle.n_rotors, weight, streams.parameters)
    lines = [mapping.describe(), f"motor model: {resolved.describe()}; commands from {motors.source}",
             _clipping_line(motors.t, forces > vehicle.force_limits[1], vehicle.force_limits)]
    setpoint = signals.get("torque_setpoint")
    if setpoint is not None:
        sp = resample(setpoint, motors.t, "hold")
        landed = signals.get("landed")
        flying = forces.sum(axis=1) > _FLYING_THRUST * weight
        if landed is not None:
            flying &= resample(landed, motors.t, "hold")[:, 0] < 0.5
        if flying.sum() >= _MIN_CHECK_SAMPLES:
            line, more = check_numbering(vehicle.allocation_matrix, forces[flying], sp[flying], setpoint.source,
                                         vehicle_path)
            lines.append(line)
            warnings += more
        else:
            lines.append(f"numbering check: too few flying samples ({int(flying.sum())}) to check")
    else:
        lines.append("numbering check: the log holds no torque set-points")
    return _Forces(Signal(motors.t, forces, "rotor forces", "N"), lines, warnings)


def _voltage_powers(values: dict[str, object]) -> list[int]:
    from cosim.config.motor import coefficient_powers

    coefficients = values.get("coefficients") or {}
    assert isinstance(coefficients, dict)
    return [coefficient_powers(k)[1] for k in coefficients]


def _signal_lines(signals: dict[str, Signal], base: str) -> list[str]:
    out = []
    for name, sig in signals.items():
        how = "base clock" if name == base else METHODS.get(name, "hold")
        out.append(f"signal {name} <- {sig.source} ({sig.unit}, {rate_hz(sig):.1f} Hz, {len(sig.t)} samples; {how})")
    return out


def assemble(streams: Streams, vehicle: Vehicle, vehicle_path: str | Path | None = None) -> FlightLog:
    """One clock, DESIGN.md frames, our rotor numbering, rotor forces in N; ConfigError on what is missing."""
    model = _motor_model(streams, vehicle, vehicle_path)
    needed = POSE + (("collective_thrust", "body_torque") if model.kind == "wrench" else ("motors",))
    _require(streams, needed)
    converted = to_enu_flu(streams)
    signals: dict[str, Signal] = {}
    notes = list(converted.notes)
    for name, sig in converted.signals.items():
        signals[name], more = clean(name, sig)
        notes += more
    empty = [n for n in needed if len(signals[n].t) < 2]
    if empty:
        raise ConfigError("fewer than 2 usable samples", path=streams.path, field=empty[0])
    forces = _wrench(signals, vehicle) if model.kind == "wrench" else _per_rotor(
        streams, signals, vehicle, model, vehicle_path)
    base = base_clock(signals, POSE)
    start = max(float(signals[n].t[0]) for n in needed)
    end = min(float(signals[n].t[-1]) for n in needed)
    t = signals[base].t[(signals[base].t >= start) & (signals[base].t <= end)]
    if len(t) < MIN_SAMPLES:
        raise ConfigError(f"only {len(t)} samples where every required signal ({', '.join(needed)}) is logged "
                          f"(at least {MIN_SAMPLES} are needed)", path=streams.path)
    t, crop_line = _flight_span(t, signals.get("landed"))
    gaps = merge([g for n in needed for g in find_gaps(signals[n].t, float(t[0]), float(t[-1]))])
    values = {n: resample(signals[n], t, METHODS[n]) for n in ("position", "velocity", "attitude", "rates")
              if n in signals}
    f = resample(forces.signal, t, "hold")
    extras = {key: resample(signals[n], t, "hold")[:, 0] for key, n in (("vbat", "battery_voltage"),
                                                                         ("landed", "landed")) if n in signals}
    contact_line = ""
    if "landed" in extras:
        on_ground = (values["position"][:, 2], f.sum(axis=1) < vehicle.mass * STANDARD_GRAVITY)
        extras["landed"], contact_line = ground_contact(extras["landed"] > 0.5, *on_ground)
    provenance = (f"format: {streams.format} (firmware {streams.firmware}, {streams.path.name})",
                  *notes, *_signal_lines(signals, base),
                  f"base clock: {base} ({rate_hz(signals[base]):.1f} Hz), {len(t)} samples, t {t[0]:.3f}-{t[-1]:.3f}"
                  " s (pose and rates linear, attitude nlerp, commands zero-order hold)",
                  *[line for line in (crop_line, contact_line) if line], *forces.lines, _gaps_line(gaps))
    return FlightLog(streams.path, t, values["position"], values["attitude"], values.get("velocity"),
                     values["rates"], f, extras, gaps, provenance,
                     tuple(forces.warnings))


def _flight_span(t: np.ndarray, landed: Signal | None) -> tuple[np.ndarray, str]:
    """The base clock without the landed stretches before the first and after the last flying sample (the
    firmware's landed flag), ``LANDED_MARGIN_S`` of each kept (idle samples the residual reads the rest height
    from). Minutes on the ground before a take-off are not flight, and no check should average over them."""
    if landed is None:
        return t, ""
    flying = np.flatnonzero(resample(landed, t, "hold")[:, 0] < 0.5)
    if len(flying) == 0:
        return t, ""
    lo, hi = float(t[flying[0]]) - LANDED_MARGIN_S, float(t[flying[-1]]) + LANDED_MARGIN_S
    keep = (t >= lo) & (t <= hi)
    if keep.all() or keep.sum() < MIN_SAMPLES:
        return t, ""
    return t[keep], (f"landed before {t[flying[0]]:.3f} s and after {t[flying[-1]]:.3f} s (the firmware's flag): "
                     f"cropped to {t[keep][0]:.3f}-{t[keep][-1]:.3f} s ({LANDED_MARGIN_S:g} s of each kept)")


def ground_contact(landed: np.ndarray, z: np.ndarray, below_weight: np.ndarray) -> tuple[np.ndarray, str]:
    """The landed flag (as 0 / 1) extended over the lift-off and touch-down it lags: forward from each landed
    stretch and back from the next, while the rotors carry less than the weight and the height stays within
    ``GROUND_MARGIN_M`` of the landed one (a take-off spool-up or a landing's thrust ramp on the ground)."""
    contact = landed.copy()
    for k in np.flatnonzero(np.diff(landed.astype(int))):
        if landed[k]:  # lift-off after sample k
            stays = below_weight[k + 1 :] & (z[k + 1 :] <= z[k] + GROUND_MARGIN_M)
            n = int(np.argmin(stays)) if not stays.all() else len(stays)
            contact[k + 1 : k + 1 + n] = True
        else:  # touch-down at sample k + 1
            stays = (below_weight[: k + 1] & (z[: k + 1] <= z[k + 1] + GROUND_MARGIN_M))[::-1]
            n = int(np.argmin(stays)) if not stays.all() else len(stays)
            contact[k + 1 - n : k + 1] = True
    added = int((contact & ~landed).sum())
    line = (f"ground contact: the landed flag extended by {added} samples over lift-off / touch-down (rotors below "
            f"the weight, height within {GROUND_MARGIN_M:g} m of the landed one)") if added else ""
    return contact.astype(float), line


def _gaps_line(gaps: tuple[tuple[float, float], ...]) -> str:
    if not gaps:
        return "gaps: none"
    shown = ", ".join(f"{a:.3f}-{b:.3f} s" for a, b in gaps[:8])
    return f"gaps: {len(gaps)} ({shown}{', ...' if len(gaps) > 8 else ''}; excluded with the filter's half window)"
