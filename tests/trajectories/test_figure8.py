"""Figure-8: analytic derivatives, smooth start and stop, closure, speeds, validation."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trajectories import Figure8, Trajectory, TrajectorySample, gerono_arc_length


def central_diff(f, t: np.ndarray, h: float) -> np.ndarray:
    return (f(t + h) - f(t - h)) / (2.0 * h)


def check_derivatives(traj, t: np.ndarray, *, h: float = 1e-5, rtol: float = 1e-6) -> None:
    smp = traj.sample(t)
    dpos = central_diff(lambda s: traj.sample(s).position_m, t, h)
    dvel = central_diff(lambda s: traj.sample(s).velocity_m_s, t, h)
    dyaw = central_diff(lambda s: traj.sample(s).yaw_rad, t, h)
    scale_v = max(1.0, float(np.abs(smp.velocity_m_s).max()))
    scale_a = max(1.0, float(np.abs(smp.acceleration_m_s2).max()))
    np.testing.assert_allclose(dpos, smp.velocity_m_s, atol=rtol * scale_v)
    np.testing.assert_allclose(dvel, smp.acceleration_m_s2, atol=1e3 * rtol * scale_a)
    np.testing.assert_allclose(dyaw, smp.yaw_rate_rad_s, atol=rtol * max(1.0, float(np.abs(dyaw).max())))


@pytest.mark.parametrize("ramp", [0.0, 0.7, 2.5])
def test_derivatives_match_finite_differences(ramp: float) -> None:
    f = Figure8(period_s=4.0, amplitude_x_m=1.5, amplitude_y_m=0.6, laps=2, ramp_s=ramp)
    t = np.linspace(0.013, f.duration_s - 0.013, 997)
    # avoid the ramp boundaries only for the abrupt case, where the velocity jumps at 0 and the end
    check_derivatives(f, t)


@settings(max_examples=25, deadline=None)
@given(a=st.floats(0.1, 5.0), b=st.floats(0.0, 3.0), period=st.floats(1.0, 20.0), laps=st.integers(1, 3),
       ramp_frac=st.floats(0.05, 1.0), t_frac=st.floats(0.001, 0.999))
def test_derivatives_property(a, b, period, laps, ramp_frac, t_frac) -> None:
    f = Figure8(period_s=period, amplitude_x_m=a, amplitude_y_m=b, laps=laps,
                ramp_s=ramp_frac * laps * period)
    check_derivatives(f, np.array([t_frac * f.duration_s]), h=1e-5, rtol=1e-5)


def test_smooth_start_and_stop() -> None:
    f = Figure8(period_s=5.0, amplitude_x_m=1.0, amplitude_y_m=0.5, laps=2, ramp_s=2.0)
    for t_edge in (0.0, f.duration_s):
        s = f.sample(t_edge)
        assert np.all(s.velocity_m_s == 0.0) and np.all(s.acceleration_m_s2 == 0.0)
    # continuity just inside: velocity grows like t^3 and acceleration like t^2 (quintic ramp)
    eps = 1e-3
    inside = f.sample(np.array([eps, f.duration_s - eps]))
    assert np.abs(inside.velocity_m_s).max() < 1e-6
    assert np.abs(inside.acceleration_m_s2).max() < 1e-3
    # held before the start and after the end
    held = f.sample(np.array([-3.0, -0.1, f.duration_s + 0.1, f.duration_s + 9.0]))
    np.testing.assert_array_equal(held.velocity_m_s, 0.0)
    np.testing.assert_allclose(held.position_m[0], f.sample(0.0).position_m)
    np.testing.assert_allclose(held.position_m[3], f.sample(f.duration_s).position_m)


def test_acceleration_continuous_across_ramp_ends() -> None:
    f = Figure8(period_s=3.0, amplitude_x_m=1.0, amplitude_y_m=0.5, laps=2, ramp_s=1.2)
    for t_b in (1.2, f.duration_s - 1.2):
        s = f.sample(np.array([t_b - 1e-7, t_b + 1e-7]))
        np.testing.assert_allclose(s.acceleration_m_s2[0], s.acceleration_m_s2[1], atol=1e-5)
        np.testing.assert_allclose(s.velocity_m_s[0], s.velocity_m_s[1], atol=1e-6)


def test_abrupt_start_has_the_classical_velocity() -> None:
    f = Figure8(period_s=2.0 * math.pi, amplitude_x_m=0.4, amplitude_y_m=0.2, laps=1, ramp_s=0.0)
    s = f.sample(0.0)
    np.testing.assert_allclose(s.velocity_m_s, [0.4, 0.4, 0.0])  # (a w, 2 b w) with w = 1
    np.testing.assert_allclose(s.position_m, [0.0, 0.0, -1.0])


@pytest.mark.parametrize("ramp", [0.0, 1.0, None])
def test_the_eight_closes_on_itself(ramp) -> None:
    f = Figure8(period_s=4.0, amplitude_x_m=2.0, amplitude_y_m=1.0, centre_m=(3.0, -1.0), laps=3, ramp_s=ramp)
    start, end = f.sample(0.0).position_m, f.sample(f.duration_s).position_m
    np.testing.assert_allclose(end, start, atol=1e-12)
    np.testing.assert_allclose(start, [3.0, -1.0, -1.0])


def test_cruise_is_periodic_and_shaped_like_gerono() -> None:
    f = Figure8(period_s=4.0, amplitude_x_m=2.0, amplitude_y_m=1.0, laps=3, ramp_s=1.0)
    t = np.linspace(1.5, 5.0, 50)
    a, b = f.sample(t).position_m, f.sample(t + 4.0).position_m
    np.testing.assert_allclose(a, b, atol=1e-12)
    x, y = a[:, 0] / 2.0, a[:, 1] / 1.0
    # Gerono: y = sin(2 th) = 2 sin th cos th, so y^2 = 4 x^2 (1 - x^2)
    np.testing.assert_allclose(y**2, 4.0 * x**2 * (1.0 - x**2), atol=1e-12)
    pos = f.sample(np.linspace(0.0, f.duration_s, 20001)).position_m
    assert pos[:, 0].max() == pytest.approx(2.0, abs=1e-6) and pos[:, 1].max() == pytest.approx(1.0, abs=1e-6)


def test_peak_speed_and_acceleration() -> None:
    f = Figure8(period_s=5.0, amplitude_x_m=1.0, amplitude_y_m=0.5, laps=2, ramp_s=2.5)
    w = 2.0 * math.pi / 5.0
    assert f.peak_speed_m_s == pytest.approx(w * math.hypot(1.0, 1.0), rel=1e-9)
    # independent: finite-difference acceleration on a grid never exceeds the reported peak by more than 1 %
    t = np.linspace(0.0, f.duration_s, 40001)
    pos = f.sample(t).position_m
    acc_fd = np.diff(pos, 2, axis=0) / (t[1] - t[0]) ** 2
    assert np.linalg.norm(acc_fd, axis=1).max() == pytest.approx(f.peak_acceleration_m_s2, rel=1e-2)
    # during cruise the acceleration peaks at w^2 max sqrt(a^2 sin^2 + 16 b^2 sin^2 2th) <= the reported peak
    th = np.linspace(0, 2 * np.pi, 100001)
    cruise = w**2 * np.sqrt(np.sin(th) ** 2 + 4.0 * np.sin(2 * th) ** 2).max()
    assert f.peak_acceleration_m_s2 >= cruise * (1 - 1e-6)


def test_mean_speed_and_the_lap_length_constant() -> None:
    assert gerono_arc_length(1.0, 0.5) == pytest.approx(6.097, abs=5e-4)
    f = Figure8.from_mean_speed(mean_speed_m_s=0.5, amplitude_x_m=0.4, laps=3, ramp_s=1.0)
    assert f.period_s == pytest.approx(6.097 * 0.4 / 0.5, rel=1e-4)
    t = np.linspace(1.0, 1.0 + f.period_s, 200001)  # one full lap at cruise
    speed = np.linalg.norm(f.sample(t).velocity_m_s, axis=1)
    assert np.trapezoid(speed, t) / f.period_s == pytest.approx(0.5, rel=1e-6)


def test_shapes_and_frames() -> None:
    ned = Figure8(period_s=4.0, altitude_m=2.5, yaw_rad=0.3)
    enu = Figure8(period_s=4.0, altitude_m=2.5, frame="enu")
    s = ned.sample(1.0)
    assert isinstance(s, TrajectorySample) and s.position_m.shape == (3,) and s.yaw_rad.shape == ()
    assert s.position_m[2] == -2.5 and enu.sample(1.0).position_m[2] == 2.5
    assert float(s.yaw_rad) == 0.3 and float(s.yaw_rate_rad_s) == 0.0
    grid = ned.sample(np.zeros((2, 5)))
    assert grid.position_m.shape == (2, 5, 3) and grid.yaw_rate_rad_s.shape == (2, 5)
    assert isinstance(ned, Trajectory)
    assert ned.duration_s == pytest.approx(4.0 + 2.0)  # one lap plus the default ramp of half a period


@pytest.mark.parametrize(("kwargs", "word"), [
    ({"period_s": 0.0}, "period_s"),
    ({"period_s": 2.0, "laps": 0}, "laps"),
    ({"period_s": 2.0, "laps": 1.5}, "laps"),
    ({"period_s": 2.0, "ramp_s": 3.0}, "ramp_s"),
    ({"period_s": 2.0, "ramp_s": -1.0}, "ramp_s"),
    ({"period_s": 2.0, "amplitude_x_m": -1.0}, "amplitude_x_m"),
    ({"period_s": 2.0, "centre_m": (1.0, 2.0, 3.0)}, "centre_m"),
    ({"period_s": 2.0, "frame": "xyz"}, "frame"),
    ({"period_s": float("nan")}, "period_s"),
])
def test_bad_parameters_are_rejected(kwargs, word) -> None:
    """The check of that very parameter fires (anchored: 'laps = 0' must not pass on the ramp_s check)."""
    with pytest.raises(ValueError, match=rf"^{word} must"):
        Figure8(**kwargs)


def test_bad_times_are_rejected() -> None:
    with pytest.raises(ValueError, match="t must be finite"):
        Figure8(period_s=2.0).sample(np.array([0.0, np.nan]))


def test_package_is_pure() -> None:
    code = ("import sys, trajectories; bad = [m for m in ('rrlqr', 'asyncio', 'pymavlink', 'mavsdk') "
            "if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_documented_defaults() -> None:
    """The documented defaults: Gerono's 8 of 0.4 m x 0.2 m at 1 m, one lap, a ramp of half a period."""
    f = Figure8(period_s=6.0)
    assert (f.amplitude_x_m, f.amplitude_y_m, f.altitude_m, f.laps, f.yaw_rad, f.frame) == (
        0.4, 0.2, 1.0, 1, 0.0, "ned")
    assert f.ramp_duration_s == 3.0 and f.duration_s == 9.0
    assert f.omega_rad_s == pytest.approx(2 * math.pi / 6.0)
    assert f.sample(0.0).position_m.tolist() == [0.0, 0.0, -1.0]


def test_lap_length_limits_and_mean_speed_arguments() -> None:
    # |cos| has kinks, so the periodic trapezoid rule is only algebraically accurate here: rel 1e-6
    assert gerono_arc_length(2.0, 0.0) == pytest.approx(8.0, rel=1e-6)  # a straight back-and-forth: 4 a
    assert gerono_arc_length(0.0, 1.0) == pytest.approx(8.0, rel=1e-6)  # 2 b |cos 2 th| integrates to 8 b
    with pytest.raises(ValueError, match="amplitude_x_m"):
        gerono_arc_length(-1.0, 0.5)
    flat = Figure8.from_mean_speed(mean_speed_m_s=1.0, amplitude_x_m=1.0, amplitude_y_m=0.0)
    assert flat.period_s == pytest.approx(4.0, rel=1e-6) and flat.amplitude_y_m == 0.0
    assert Figure8.from_mean_speed(amplitude_x_m=1.0).amplitude_y_m == 0.5
    bad = (({"mean_speed_m_s": 0.0}, "mean_speed_m_s"), ({"amplitude_x_m": 0.0}, "amplitude_x_m"),
           ({"amplitude_y_m": -0.1}, "amplitude_y_m"))
    for kwargs, word in bad:
        with pytest.raises(ValueError, match=rf"^{word} must"):
            Figure8.from_mean_speed(**kwargs)


def test_yaw_and_frame_pass_through() -> None:
    f = Figure8(period_s=4.0, yaw_rad=-1.25, frame="enu", altitude_m=3.0, centre_m=(1.0, 2.0))
    s = f.sample(np.array([0.0, 1.0, 2.5]))
    np.testing.assert_array_equal(s.yaw_rad, -1.25)
    np.testing.assert_array_equal(s.yaw_rate_rad_s, 0.0)
    np.testing.assert_array_equal(s.position_m[:, 2], 3.0)
    assert s.frame == "enu"
    np.testing.assert_allclose(s.position_m[0, :2], [1.0, 2.0])


def test_peak_speed_of_an_abrupt_start_is_the_cruise_speed() -> None:
    f = Figure8(period_s=2.0, amplitude_x_m=1.0, amplitude_y_m=0.25, ramp_s=0.0)
    assert f.peak_speed_m_s == pytest.approx(math.pi * math.hypot(1.0, 0.5), rel=1e-12)
    t = np.linspace(0.0, f.duration_s, 20001)
    assert np.linalg.norm(f.sample(t).velocity_m_s, axis=1).max() <= f.peak_speed_m_s * (1 + 1e-12)


def test_default_mean_speed_is_half_a_metre_per_second() -> None:
    f = Figure8.from_mean_speed(amplitude_x_m=0.4)
    assert f.period_s == pytest.approx(gerono_arc_length(0.4, 0.2) / 0.5, rel=1e-12)


def test_peak_acceleration_of_an_abrupt_start_is_the_cruise_peak() -> None:
    """No ramp: the grid must still be dense (a lap's 2000 points), the peak is the cruise's analytic one."""
    f = Figure8(period_s=2.0, amplitude_x_m=1.0, amplitude_y_m=0.25, ramp_s=0.0)
    w = math.pi
    th = np.linspace(0, 2 * np.pi, 200001)
    cruise = w**2 * np.sqrt(np.sin(th) ** 2 + (4 * 0.25) ** 2 * np.sin(2 * th) ** 2).max()
    assert f.peak_acceleration_m_s2 == pytest.approx(cruise, rel=1e-5)
