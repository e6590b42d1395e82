"""Reference trajectories: analytic derivatives are the derivatives of p(t); shapes, timing and blends are right.

Derivatives are checked against central differences with h = 1e-5 s: the truncation error is h²/6 |p'''| (about
1e-10 here) and the rounding error eps |p| / h (about 1e-10), so 1e-7 is a tolerance with a wide margin that a
wrong factor (2π, ω, a sign) could never meet.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from cosim.scenario.reference import (
    Circle,
    Hover,
    Lemniscate,
    Reference,
    ReferenceSample,
    Transition,
    Waypoints,
    build_reference,
    minimum_jerk,
    switch_reference,
    wrap_angle,
)
from cosim.scenario.reference_specs import CircleSpec, HoverSpec, LemniscateSpec, WaypointsSpec

H = 1e-5
TOL = 1e-7

CIRCLE = Circle((0.5, -0.2, 1.2), radius=0.8, period=6.0, yaw=0.3)
LEMNISCATE = Lemniscate((0.1, 0.2, 1.0), a=1.2, period=9.0, yaw=-0.2)
WAYPOINTS = Waypoints([(0, 0, 1), (1, 0, 1.5), (1, 2, 1.5), (-1, 0.5, 0.7)], segment_time=2.5, yaw=0.4, t0=1.0)
REFERENCES: dict[str, Reference] = {
    "hover": Hover((0.3, -0.4, 1.1), yaw=0.5),
    "waypoints": WAYPOINTS,
    "circle": CIRCLE,
    "circle_facing": Circle((0, 0, 1), radius=0.5, period=4.0, face_velocity=True, t0=2.0),
    "lemniscate": LEMNISCATE,
    "transition": Transition(CIRCLE, LEMNISCATE, t0=2.0, duration=3.0),
    "transition_nested": Transition(Transition(WAYPOINTS, CIRCLE, 1.5, 2.0), LEMNISCATE, 2.5, 4.0),
}
TIMES = np.linspace(0.0, 12.0, 241)[1:]  # includes segment boundaries and transition ends
# The minimum-jerk profile is C² with a jump in jerk at the ends of every segment and blend, where a central
# difference of a (or a second difference of p) is off by about h·|jerk|/4: check a a little away from them.
TIMES_OFF = TIMES + 0.0123


def _fd(f: Reference, t: float, attr: str) -> np.ndarray:
    return (np.asarray(getattr(f.at(t + H), attr)) - np.asarray(getattr(f.at(t - H), attr))) / (2 * H)


@pytest.mark.parametrize("name", REFERENCES)
def test_velocity_is_the_derivative_of_position(name: str) -> None:
    ref = REFERENCES[name]
    for t in TIMES:
        np.testing.assert_allclose(ref.at(t).v, _fd(ref, t, "p"), atol=TOL, err_msg=f"{name} at t = {t}")


@pytest.mark.parametrize("name", REFERENCES)
def test_acceleration_is_the_derivative_of_velocity(name: str) -> None:
    ref = REFERENCES[name]
    for t in TIMES_OFF:
        np.testing.assert_allclose(ref.at(t).a, _fd(ref, t, "v"), atol=TOL * 10, err_msg=f"{name} at t = {t}")


@pytest.mark.parametrize("name", REFERENCES)
def test_acceleration_is_the_second_difference_of_position(name: str) -> None:
    """Straight from p(t); h = 1e-3 here, since the second difference's rounding error is eps |p| / h²."""
    ref, h = REFERENCES[name], 1e-3
    for t in TIMES_OFF[:-5:3]:
        second = (ref.at(t + h).p - 2 * ref.at(t).p + ref.at(t - h).p) / h**2
        np.testing.assert_allclose(ref.at(t).a, second, atol=5e-5, err_msg=f"{name} at t = {t}")


@pytest.mark.parametrize("name", REFERENCES)
def test_samples_are_well_formed(name: str) -> None:
    s = REFERENCES[name].at(3.3)
    assert isinstance(s, ReferenceSample)
    assert all(np.shape(x) == (3,) for x in (s.p, s.v, s.a)) and isinstance(s.yaw, float)
    arr = s.as_array()
    assert arr.shape == (10,) and arr.dtype == np.float64
    np.testing.assert_array_equal(arr, [*s.p, *s.v, *s.a, s.yaw])  # the StateMsg reference layout
    arr[:] = 7.0  # a fresh array: the caller may write into it without changing the reference
    np.testing.assert_array_equal(REFERENCES[name].at(3.3).as_array(), s.as_array())


def test_minimum_jerk_profile() -> None:
    assert minimum_jerk(0.0) == (0.0, 0.0, 0.0) and minimum_jerk(1.0) == (1.0, 0.0, 0.0)
    assert minimum_jerk(-3.0) == (0.0, 0.0, 0.0) and minimum_jerk(7.0) == (1.0, 0.0, 0.0)
    s, ds, dds = minimum_jerk(0.5)
    assert s == pytest.approx(0.5) and ds == pytest.approx(1.875) and dds == pytest.approx(0.0, abs=1e-12)
    taus = np.linspace(0.0, 1.0, 101)
    values = [minimum_jerk(float(x))[0] for x in taus]
    assert np.all(np.diff(values) >= 0), "monotone: a blend never overshoots"
    for tau in (1e-4, 0.3, 0.77, 1 - 1e-4):
        h = 1e-6
        assert minimum_jerk(tau)[1] == pytest.approx(
            (minimum_jerk(tau + h)[0] - minimum_jerk(tau - h)[0]) / (2 * h), abs=1e-8)
        assert minimum_jerk(tau)[2] == pytest.approx(
            (minimum_jerk(tau + h)[1] - minimum_jerk(tau - h)[1]) / (2 * h), abs=1e-6)


def test_hover_is_constant_and_read_only() -> None:
    ref = Hover((1.0, 2.0, 3.0), yaw=0.25)
    for t in (-5.0, 0.0, 1e-3, 17.0, 1e6):
        s = ref.at(t)
        np.testing.assert_array_equal(s.p, [1.0, 2.0, 3.0])
        np.testing.assert_array_equal(s.v, 0.0)
        np.testing.assert_array_equal(s.a, 0.0)
        assert s.yaw == 0.25
    with pytest.raises(ValueError):
        ref.at(0.0).p[0] = 9.0  # shared between calls, so it cannot be mutated by a caller


def test_circle_radius_period_speed() -> None:
    c, r, period = np.array([0.5, -0.2, 1.2]), 0.8, 6.0
    w = 2 * math.pi / period
    s0 = CIRCLE.at(0.0)
    np.testing.assert_allclose(s0.p, c + np.array([r, 0, 0]), atol=1e-15)  # starts at centre + (r, 0, 0)
    assert s0.v[1] > 0, "counter-clockwise seen from above"
    for t in np.linspace(0.0, 2 * period, 97):
        s = CIRCLE.at(float(t))
        assert np.linalg.norm((s.p - c)[:2]) == pytest.approx(r, abs=1e-12)
        assert s.p[2] == c[2] and s.v[2] == 0.0 and s.a[2] == 0.0
        assert np.linalg.norm(s.v) == pytest.approx(r * w, abs=1e-12)  # speed 2πr / period
        assert np.linalg.norm(s.a) == pytest.approx(r * w * w, abs=1e-12)  # centripetal
        np.testing.assert_allclose(s.a, -w * w * (s.p - c), atol=1e-12)  # pointing at the centre
        np.testing.assert_allclose(CIRCLE.at(float(t) + period).p, s.p, atol=1e-12)  # one revolution per period
        assert s.yaw == 0.3
    np.testing.assert_allclose(CIRCLE.at(period / 4).p, c + np.array([0, r, 0]), atol=1e-12)


def test_circle_face_velocity_and_start_time() -> None:
    ref = Circle((0, 0, 1), radius=0.5, period=4.0, face_velocity=True, t0=2.0)
    np.testing.assert_allclose(ref.at(2.0).p, [0.5, 0.0, 1.0], atol=1e-15)  # its clock starts at t0
    for t in np.linspace(2.0, 10.0, 33):
        s = ref.at(float(t))
        assert wrap_angle(s.yaw - math.atan2(s.v[1], s.v[0])) == pytest.approx(0.0, abs=1e-12)
        assert -math.pi <= s.yaw < math.pi


def test_lemniscate_shape() -> None:
    c, a, period = np.array([0.1, 0.2, 1.0]), 1.2, 9.0
    np.testing.assert_allclose(LEMNISCATE.at(0.0).p, c, atol=1e-15)  # starts at the crossing point
    pts = np.array([LEMNISCATE.at(float(t)).p for t in np.linspace(0.0, period, 3601)])
    assert np.max(pts[:, 0] - c[0]) == pytest.approx(a, abs=1e-6)  # Gerono: half-width a in x
    assert np.max(pts[:, 1] - c[1]) == pytest.approx(a / 2, abs=1e-6)  # half-height a/2 in y
    np.testing.assert_allclose(pts[:, 2], c[2])
    np.testing.assert_allclose(LEMNISCATE.at(2.0 + period).p, LEMNISCATE.at(2.0).p, atol=1e-12)
    np.testing.assert_allclose(LEMNISCATE.at(period / 2).p, c, atol=1e-12)  # crosses again half way
    # Gerono's curve x⁴ = a² (x² − y²), i.e. y² = x² (a² − x²) / a².
    x, y = pts[:, 0] - c[0], pts[:, 1] - c[1]
    np.testing.assert_allclose(y**2, x**2 * (a**2 - x**2) / a**2, atol=1e-12)


def test_waypoints_endpoints_and_rest() -> None:
    pts = np.array([(0, 0, 1), (1, 0, 1.5), (1, 2, 1.5), (-1, 0.5, 0.7)], dtype=float)
    T, t0 = 2.5, 1.0
    assert WAYPOINTS.end_time == t0 + 3 * T
    for i, p in enumerate(pts):
        s = WAYPOINTS.at(t0 + i * T)
        np.testing.assert_allclose(s.p, p, atol=1e-12)
        np.testing.assert_allclose(s.v, 0.0, atol=1e-12)  # rest at every point
        np.testing.assert_allclose(s.a, 0.0, atol=1e-12)
    for t in (-4.0, 0.0, 0.999):  # before its start: hold the first point
        np.testing.assert_array_equal(WAYPOINTS.at(t).p, pts[0])
    for t in (t0 + 3 * T, 50.0, 1e5):  # after the end: hold the last point
        s = WAYPOINTS.at(t)
        np.testing.assert_array_equal(s.p, pts[-1])
        np.testing.assert_array_equal(s.v, 0.0)
    mid = WAYPOINTS.at(t0 + 0.5 * T)
    np.testing.assert_allclose(mid.p, (pts[0] + pts[1]) / 2, atol=1e-12)  # symmetric profile
    np.testing.assert_allclose(mid.v, 1.875 * (pts[1] - pts[0]) / T, atol=1e-12)  # peak speed 15/8 Δ/T
    for t in np.linspace(t0, t0 + T, 50):  # on the straight line between the points
        d = WAYPOINTS.at(float(t)).p - pts[0]
        assert np.linalg.norm(np.cross(d, pts[1] - pts[0])) < 1e-12
    assert WAYPOINTS.at(3.0).yaw == 0.4
    single = Waypoints([(1, 1, 1)], segment_time=1.0)
    np.testing.assert_array_equal(single.at(5.0).p, [1, 1, 1])


def test_transition_is_continuous_at_both_ends() -> None:
    old, new = CIRCLE, LEMNISCATE
    t0, d = 2.0, 3.0
    tr = Transition(old, new, t0, d)
    for t in (t0, t0 + d):
        before, after = tr.at(t - 1e-9), tr.at(t + 1e-9)
        np.testing.assert_allclose(before.p, after.p, atol=1e-7)
        np.testing.assert_allclose(before.v, after.v, atol=1e-7)
        np.testing.assert_allclose(before.a, after.a, atol=1e-6)  # minimum jerk: s̈ = 0 at the ends as well
    for field in ("p", "v", "a"):
        np.testing.assert_allclose(getattr(tr.at(t0), field), getattr(old.at(t0), field), atol=1e-12)
        np.testing.assert_allclose(getattr(tr.at(t0 + d), field), getattr(new.at(t0 + d), field), atol=1e-12)
    np.testing.assert_array_equal(tr.at(1.0).p, old.at(1.0).p)
    np.testing.assert_array_equal(tr.at(7.0).p, new.at(7.0).p)
    np.testing.assert_allclose(tr.at(t0 + d / 2).p, (old.at(t0 + d / 2).p + new.at(t0 + d / 2).p) / 2, atol=1e-12)


def test_transition_between_hovers_is_minimum_jerk() -> None:
    a, b = Hover((0, 0, 1)), Hover((0.3, 0, 1), yaw=3.0)
    tr = Transition(a, b, 10.0, 2.0)
    s, ds, dds = minimum_jerk(0.25)
    sample = tr.at(10.5)
    np.testing.assert_allclose(sample.p, [0.3 * s, 0, 1], atol=1e-15)
    np.testing.assert_allclose(sample.v, [0.3 * ds / 2.0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(sample.a, [0.3 * dds / 4.0, 0, 0], atol=1e-15)


def test_transition_yaw_turns_the_short_way() -> None:
    tr = Transition(Hover((0, 0, 1), yaw=3.0), Hover((0, 0, 1), yaw=-3.0), 0.0, 1.0)
    yaws = [tr.at(float(t)).yaw for t in np.linspace(0.0, 1.0, 51)]
    dist = [abs(wrap_angle(y - 3.0)) for y in yaws]
    assert max(dist) <= 2 * math.pi - 6.0 + 1e-12, "through ±π, not through 0"
    assert tr.at(1.0).yaw == -3.0


def test_zero_length_transition_is_a_jump() -> None:
    tr = Transition(Hover((0, 0, 1)), Hover((1, 0, 1)), 5.0, 0.0)
    assert tr.at(4.999).p[0] == 0.0 and tr.at(5.0).p[0] == 1.0
    with pytest.raises(ValueError):
        Transition(Hover((0, 0, 1)), Hover((1, 0, 1)), 5.0, -1.0)


def test_build_reference_from_specs_with_time_shift() -> None:
    hover = build_reference(HoverSpec(kind="hover", position=(1, 2, 3), yaw=0.1), 4.0)
    assert isinstance(hover, Hover) and hover.at(0.0).yaw == 0.1
    wp = build_reference(WaypointsSpec(kind="waypoints", points=((0, 0, 1), (0, 0, 2)), segment_time=2.0), 10.0)
    np.testing.assert_array_equal(wp.at(10.0).p, [0, 0, 1])  # its own clock starts at t0 = 10
    np.testing.assert_allclose(wp.at(12.0).p, [0, 0, 2])
    circle = build_reference(CircleSpec(kind="circle", center=(0, 0, 1), radius=0.5, period=2.0), 3.0)
    np.testing.assert_allclose(circle.at(3.0).p, [0.5, 0, 1], atol=1e-15)
    lem = build_reference(LemniscateSpec(kind="lemniscate", center=(0, 0, 1), a=0.5, period=2.0), 3.0)
    np.testing.assert_allclose(lem.at(3.0).p, [0, 0, 1], atol=1e-15)
    with pytest.raises(ValueError):
        Circle((0, 0, 1), radius=0.0, period=1.0)


def test_switch_reference() -> None:
    current = Hover((0, 0, 1))
    spec = HoverSpec(kind="hover", position=(1, 0, 1))
    jump = switch_reference(current, spec, 2.0, 0.0)
    assert isinstance(jump, Hover)
    blend = switch_reference(current, spec, 2.0, 1.0)
    assert isinstance(blend, Transition)
    assert blend.at(2.0).p[0] == 0.0 and blend.at(3.0).p[0] == 1.0


def test_at_is_fast() -> None:
    """The master calls at(t) every 4 ms tick: it must cost a few µs, not a noticeable part of the budget."""
    worst = 0.0
    for name in ("hover", "waypoints", "circle", "lemniscate", "transition"):
        ref = REFERENCES[name]
        n = 5000
        t_start = time.perf_counter()
        for k in range(n):
            ref.at(k * 0.004)
        worst = max(worst, (time.perf_counter() - t_start) / n)
    assert worst < 50e-6, f"{worst * 1e6:.1f} µs per call"
