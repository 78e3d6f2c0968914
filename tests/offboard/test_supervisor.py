"""The tracking watch alone (pure): each check fires on its own boundary, and good tracking never trips it."""

import math

import numpy as np
import pytest

from offboard import AbortLimits, Geofence, TrackingMonitor
from offboard.flight._supervisor import DIVERGENCE_DEFAULT, divergence_limits, stale_sample
from trajectories import Figure8

DT = 0.01


def feed(monitor, errors, *, saturated=None, heights=None):
    """Feed samples at 100 Hz; return (index, cause) of the first abort, or (None, None)."""
    for k, e in enumerate(errors):
        sat = bool(saturated[k]) if saturated is not None else False
        h = heights[k] if heights is not None else 2.0
        cause = monitor.update(k * DT, e, sat, h)
        if cause is not None:
            return k, cause
    return None, None


def test_error_bound_fires_just_beyond_the_bound():
    lim = AbortLimits(abort_error_m=1.0)
    k, cause = feed(TrackingMonitor(lim), [0.5, 1.0, 1.0001])
    assert k == 2 and "beyond the bound 1 m (--abort-error)" in cause


def test_altitude_floor_fires_just_below_the_floor():
    k, cause = feed(TrackingMonitor(AbortLimits(min_altitude_m=0.5)), [0.1] * 3, heights=[0.6, 0.5, 0.4999])
    assert k == 2 and "below the floor 0.5 m (--min-altitude)" in cause


def test_saturation_fires_after_the_timeout_and_a_break_resets_it():
    lim = AbortLimits(saturation_timeout_s=1.0)
    n = 300
    sat = np.ones(n, dtype=bool)
    sat[80] = False  # one unsaturated period restarts the count
    k, cause = feed(TrackingMonitor(lim), [0.05] * n, saturated=sat)
    assert cause is not None and "saturated" in cause
    assert k == 81 + 101  # first period more than 1 s after the run that began at index 81


def test_an_exponentially_growing_error_is_caught_long_before_the_bound():
    lim = AbortLimits()
    t = np.arange(400) * DT
    errors = 0.05 * np.exp(t / 0.5)  # doubles every 0.35 s, as an unstable loop does
    k, cause = feed(TrackingMonitor(lim), errors)
    assert cause is not None and "diverging" in cause
    assert errors[k] < lim.abort_error_m / 2
    # the window must be full and the floor passed
    assert t[k] >= lim.divergence_window_s and errors[k] >= lim.divergence_floor_m


@pytest.mark.parametrize("seed", range(5))
def test_good_tracking_with_noise_and_bounded_oscillation_never_trips(seed):
    rng = np.random.default_rng(seed)
    t = np.arange(2000) * DT
    errors = 0.1 + 0.08 * np.abs(np.sin(2 * math.pi * t / 3.0)) + rng.normal(0, 0.01, t.size)
    k, cause = feed(TrackingMonitor(AbortLimits()), np.abs(errors))
    assert cause is None, (k, cause)


def test_a_large_but_steady_error_is_not_divergence():
    _, cause = feed(TrackingMonitor(AbortLimits()), [0.8] * 500)
    assert cause is None


def test_a_step_that_stops_growing_is_not_divergence():
    # grows by 3x over 0.2 s then stays: the rise is not sustained at every check of the window
    e = np.r_[np.full(50, 0.1), np.linspace(0.1, 0.3, 20), np.full(200, 0.3)]
    k, cause = feed(TrackingMonitor(AbortLimits()), e)
    assert cause is None, (k, cause)


def test_a_lag_that_builds_up_in_a_turn_and_levels_off_is_not_divergence():
    # the campaign's false aborts: a lagging P loop's error rising from 0.11 to 0.25 m within 0.4 s in a
    # turn (first-order approach to 0.3 m), bounded well below the 1 m error bound
    t = np.arange(300) * DT
    e = 0.3 - 0.19 * np.exp(-t / 0.25)
    lim = AbortLimits()
    assert e[40] > 0.25 and e[40] >= lim.divergence_growth * e[0] * 0.95  # what the old test aborted on
    k, cause = feed(TrackingMonitor(lim), np.r_[np.full(30, 0.11), e])
    assert cause is None, (k, cause)


def test_geometric_growth_with_ripple_is_still_caught():
    # an unstable loop whose error oscillates while it grows (a flipped gain through the velocity loop)
    t = np.arange(400) * DT
    e = 0.05 * np.exp(t / 0.45) * (1.0 + 0.15 * np.sin(2 * math.pi * t / 0.37))
    k, cause = feed(TrackingMonitor(AbortLimits()), e)
    assert cause is not None and "diverging" in cause
    assert e[k] < 0.6


def test_the_sustain_rule_holds_at_its_power():
    # five samples 0.1 s apart fill the 0.4 s window exactly: first half x3, second half 3 ** p
    def cause(p: float) -> str | None:
        mon = TrackingMonitor(AbortLimits())
        out = None
        for k, e in enumerate((0.1, 0.17, 0.3, 0.3 * 3 ** (p / 2), 0.3 * 3 ** p)):
            out = mon.update(0.1 * k, e, False, 2.0)
        return out

    assert cause(0.71) is not None and "diverging" in cause(0.71)
    assert cause(0.69) is None


@pytest.mark.parametrize(("field", "value"), [
    ("abort_error_m", 0.0), ("min_altitude_m", -1.0), ("saturation_timeout_s", math.nan),
    ("divergence_points", 2), ("divergence_growth", 1.0), ("divergence_sustain", 0.0),
    ("divergence_sustain", 1.5),
])
def test_bad_limits_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        AbortLimits(**{field: value})


# --- the divergence test's switch, the geofence, staleness (pure) ------------------------------------------
def test_divergence_off_leaves_an_unstable_loop_to_the_error_bound():
    t = np.arange(400) * DT
    errors = 0.05 * np.exp(t / 0.5)
    on = feed(TrackingMonitor(AbortLimits()), errors)
    off_limits = AbortLimits(**divergence_limits("off"))
    k, cause = feed(TrackingMonitor(off_limits), errors)
    assert "diverging" in on[1] and on[0] < k
    assert "beyond the bound" in cause and k == int(np.argmax(errors > off_limits.abort_error_m))
    assert "divergence test off" in off_limits.describe() and "diverging" in AbortLimits().describe()


def test_the_divergence_option_sets_window_and_growth():
    lim = AbortLimits(**divergence_limits("0.8,3"))
    assert (lim.divergence_window_s, lim.divergence_growth, lim.divergence) == (0.8, 3.0, True)
    assert divergence_limits(DIVERGENCE_DEFAULT) == {"divergence_window_s": AbortLimits.divergence_window_s,
                                                     "divergence_growth": AbortLimits.divergence_growth}
    # the same error, 0.05 m doubling every 0.35 s: a longer window and a larger growth catch it later
    t = np.arange(600) * DT
    errors = 0.05 * np.exp(t / 0.5)
    low = {"abort_error_m": 10.0, "divergence_floor_m": 0.01}  # the window decides, not the floor
    k_default, _ = feed(TrackingMonitor(AbortLimits(**low)), errors)
    k_slow, cause = feed(TrackingMonitor(AbortLimits(**low, **divergence_limits("0.8,3"))), errors)
    assert "diverging" in cause and "in 0.80 s" in cause
    assert t[k_default] == pytest.approx(0.4) and t[k_slow] == pytest.approx(0.8)


@pytest.mark.parametrize("text", ["0.4", "0,2", "0.4,1", "0.4,nan", "on", "inf,2", ""])
def test_bad_divergence_options_are_refused(text):
    with pytest.raises(ValueError, match="--divergence must be off or WINDOW_S,GROWTH"):
        divergence_limits(text)


def test_the_geofence_fires_just_outside_its_cylinder_and_not_without_a_position():
    fence = Geofence(radius_m=20.0, height_m=10.0)
    assert fence.breach(20.0, 10.0) is None
    assert fence.breach(math.nan, math.nan) is None
    assert "left the geofence: 20.001 m from the take-off point" in fence.breach(20.001, 1.0)
    assert "left the geofence: 10.001 m above the take-off point" in fence.breach(1.0, 10.001)
    assert Geofence.parse("5,3") == Geofence(5.0, 3.0)
    for bad in ("5", "0,3", "5,-1", "a,b", "5,inf"):
        with pytest.raises(ValueError, match="--geofence must be RADIUS,HEIGHT"):
            Geofence.parse(bad)


def test_a_plan_is_checked_against_the_fence_by_its_farthest_point():
    fence = Geofence(radius_m=2.5, height_m=3.0)
    f8 = Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)
    fence.check_trajectory(f8)  # 2 m from the take-off point at most, 2 m high
    with pytest.raises(ValueError, match=r"reaches 2 m from the take-off point, beyond the 1.9 m radius"):
        Geofence(radius_m=1.9, height_m=3.0).check_trajectory(f8)
    with pytest.raises(ValueError, match=r"reaches 2 m above the take-off point, above the 1.5 m height"):
        Geofence(radius_m=2.5, height_m=1.5).check_trajectory(f8)
    with pytest.raises(ValueError, match="refused before arming"):
        fence.check_plan("a plan", math.nan, 1.0)


def test_staleness_on_the_vehicle_clock_in_lockstep_and_on_both_clocks_in_real_time():
    def stale(wall, vehicle, lockstep):
        return stale_sample(wall_age_s=wall, vehicle_age_s=vehicle, stale_after_s=0.2, lockstep=lockstep,
                            dead_link_s=1.0)

    # a 0.22 s stall with the vehicle's clock paused: stale in real time only
    assert stale(0.22, 0.0, lockstep=True) is None
    assert stale(0.22, 0.0, lockstep=False) == ("telemetry lost: latest sample 0.22 s old "
                                                "(--stale-after 0.2 s)")
    # the vehicle's clock ran on past the sample (its other messages show it): stale on both
    for lockstep in (True, False):
        assert "0.25 s old on the vehicle's clock" in stale(0.01, 0.25, lockstep)
    # a dead link: the wall clock still bounds a lockstep vehicle
    assert stale(0.99, 0.0, lockstep=True) is None
    assert "for 1.01 s of wall time (a dead link after 1 s)" in stale(1.01, 0.0, lockstep=True)
    assert stale(math.inf, 0.0, lockstep=True) is not None
