"""The tracking watch's limits as a user meets them: the Python defaults are those of ``offboard fly`` and of
the documentation, each limit exercised just inside and just outside, non-finite samples refused.

Sample times are exact binary fractions (1/128 s, 1/8 s), so "just inside" and "just outside" do not depend
on rounding."""

import math
import re
from pathlib import Path

import pytest

from offboard import AbortLimits, TrackingMonitor
from offboard.cli import build_parser

DT = 1.0 / 128.0  # s, exact in binary
HEIGHT = 2.0  # m, well above every floor
DOCS = Path(__file__).resolve().parents[2] / "docs" / "real-vehicle.md"


def _documented_divergence() -> tuple[float, float, float]:
    """The divergence rule as the documentation states it: (window s, growth factor, floor m)."""
    text = " ".join(DOCS.read_text(encoding="utf-8").split())
    m = re.search(r"error growing at every check over ([0-9.]+) s to twice its value and above ([0-9.]+) m",
                  text)
    assert m is not None, f"{DOCS.name} no longer states the divergence rule in the form this test reads"
    return float(m.group(1)), 2.0, float(m.group(2))


def _first_abort(monitor: TrackingMonitor, errors, *, dt: float = DT, saturated=None, heights=None):
    """Feed samples ``dt`` apart from t = 0; (index, cause) of the first abort, or (None, None)."""
    for k, e in enumerate(errors):
        sat = bool(saturated[k]) if saturated is not None else False
        h = heights[k] if heights is not None else HEIGHT
        cause = monitor.update(k * dt, float(e), sat, h)
        if cause is not None:
            return k, cause
    return None, None


def _geometric(e0: float, factor_per_s: float, n: int) -> list[float]:
    """``e0 * factor_per_s ** t`` at the sample times ``k * DT``, k < n."""
    return [e0 * factor_per_s ** (k * DT) for k in range(n)]


# --- the defaults -----------------------------------------------------------------------------------------
def test_the_python_defaults_are_the_ones_offboard_fly_flies_under():
    """A Flight built in Python with AbortLimits() aborts where `offboard fly` without options does."""
    args = build_parser().parse_args(["fly"])
    lim = AbortLimits()
    assert lim.min_altitude_m == args.min_altitude
    assert lim.abort_error_m == args.abort_error
    assert lim.saturation_timeout_s == args.saturation_timeout


def test_the_default_error_bound_is_exercised_at_the_cli_default():
    bound = build_parser().parse_args(["fly"]).abort_error
    assert _first_abort(TrackingMonitor(), [0.5 * bound, bound]) == (None, None)  # at the bound: go on
    k, cause = _first_abort(TrackingMonitor(), [0.5 * bound, bound, math.nextafter(bound, math.inf)])
    assert k == 2 and "--abort-error" in cause


def test_the_default_altitude_floor_is_exercised_at_the_cli_default():
    floor = build_parser().parse_args(["fly"]).min_altitude
    heights = [2.0 * floor, floor, math.nextafter(floor, 0.0)]
    k, cause = _first_abort(TrackingMonitor(), [0.1] * 3, heights=heights)
    assert k == 2 and "--min-altitude" in cause


def test_the_default_saturation_timeout_is_exercised_at_the_cli_default():
    timeout = build_parser().parse_args(["fly"]).saturation_timeout
    dt = 1.0 / 8.0
    n_inside = round(timeout / dt) + 1  # the run is exactly the timeout long at its last sample: go on
    inside = _first_abort(TrackingMonitor(), [0.05] * n_inside, dt=dt, saturated=[True] * n_inside)
    assert inside == (None, None)
    n = n_inside + 1
    k, cause = _first_abort(TrackingMonitor(), [0.05] * n, dt=dt, saturated=[True] * n)
    assert k == n_inside and "--saturation-timeout" in cause


def test_the_default_divergence_window_is_the_documented_one():
    """An error growing fast (x e every 0.2 s): no divergence before the documented window is full, then at
    once."""
    window, _, _ = _documented_divergence()
    full = math.ceil(window / DT)  # first sample with a full window behind it
    errors = _geometric(0.1, math.exp(5.0), full + 1)  # 0.1 m to 0.76 m: inside the 1 m bound
    assert max(errors) < AbortLimits().abort_error_m
    k, cause = _first_abort(TrackingMonitor(), errors)
    assert k == full and "diverging" in cause, (k, cause)


def test_the_default_divergence_floor_is_the_documented_one():
    """The same fast growth from 2 cm: diverging at the first sample at or above the documented floor."""
    _, _, floor = _documented_divergence()
    errors = _geometric(0.02, math.exp(5.0), 200)
    k, cause = _first_abort(TrackingMonitor(), errors)
    first_above = next(i for i, e in enumerate(errors) if e >= floor)
    assert first_above * DT > 0.5  # the window was full long before: the floor decides
    assert k == first_above and "diverging" in cause, (k, cause)


@pytest.mark.parametrize(("factor", "diverging"), [(0.95, False), (1.05, True)])
def test_the_default_divergence_growth_is_the_documented_one(factor, diverging):
    """Geometric growth a little slower (faster) than the documented factor per window: left to the error
    bound (caught as divergence before it)."""
    window, growth, _ = _documented_divergence()
    span = math.ceil(window / DT) * DT  # the window the samples fill
    errors = _geometric(0.1, (factor * growth) ** (1.0 / span), 1000)
    k, cause = _first_abort(TrackingMonitor(), errors)
    assert cause is not None
    if diverging:
        assert "diverging" in cause and errors[k] < AbortLimits().abort_error_m
    else:
        assert "--abort-error" in cause


# --- the checks at their boundaries (explicit limits) ------------------------------------------------------
def test_the_saturation_timeout_fires_only_beyond_it():
    lim = AbortLimits(saturation_timeout_s=0.5)
    dt = 1.0 / 8.0
    n = 5  # the last sample 0.5 s after the first saturated one
    assert _first_abort(TrackingMonitor(lim), [0.05] * n, dt=dt, saturated=[True] * n) == (None, None)
    k, _ = _first_abort(TrackingMonitor(lim), [0.05] * (n + 1), dt=dt, saturated=[True] * (n + 1))
    assert k == n


def test_geometric_growth_sampled_at_an_even_number_of_points_is_divergence():
    """Four points (the window's middle between two of them): an error doubling at every point diverges."""
    lim = AbortLimits(divergence_window_s=0.375, divergence_points=4)
    dt = 0.125
    errors = [0.1 * 2.0 ** k for k in range(4)]  # 0.1 .. 0.8 m, below the 1 m bound
    k, cause = _first_abort(TrackingMonitor(lim), errors, dt=dt)
    assert k == 3 and "diverging" in cause, (k, cause)


# --- bad samples and bad limits ---------------------------------------------------------------------------
@pytest.mark.parametrize(("error", "height"), [
    (math.nan, HEIGHT), (math.inf, HEIGHT), (0.1, math.nan), (0.1, math.inf), (0.1, -math.inf),
    (math.nan, math.nan),
])
def test_a_non_finite_error_or_height_aborts(error, height):
    mon = TrackingMonitor()
    assert mon.update(0.0, 0.2, False, HEIGHT) is None
    cause = mon.update(DT, error, False, height)
    assert cause is not None and "non-finite" in cause
    assert mon.max_error_m == 0.2  # the largest finite error seen, not the bad sample


def test_the_largest_error_is_the_largest_finite_one_fed():
    errors = [0.3, 0.1, 0.45, 0.2, 0.05]
    mon = TrackingMonitor()
    for k, e in enumerate(errors):
        assert mon.update(k * DT, e, False, HEIGHT) is None
    assert mon.max_error_m == max(errors)


@pytest.mark.parametrize(("field", "value"), [
    ("divergence_floor_m", 0.0), ("divergence_floor_m", -0.1), ("divergence_window_s", 0.0),
    ("divergence_points", 3.0), ("divergence_growth", math.inf), ("abort_error_m", math.inf),
])
def test_more_bad_limits_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        AbortLimits(**{field: value})
