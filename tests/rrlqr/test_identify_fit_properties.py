"""The output-error fit's definitions and rules on known inputs: fit percent, initial state, history,
excitation, groups, confidence, plausibility."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from rrlqr.identify import (
    TAU_MAX_S,
    NotExcitedError,
    estimate_structure,
    fit_axis,
    fit_structure,
    implausibility,
    nrmse_fit_percent,
    simulate,
    static_gain,
    time_constant_s,
)
from rrlqr.identify._fit import _Segments, split_blocks, step_overshoot_percent

DT = 0.01


def _prbs(n: int, seed: int, hold: int = 25, amp: float = 0.5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.repeat(rng.choice([-amp, amp], size=n // hold + 1), hold)[:n]


def _loop(u: np.ndarray, a: list[float], b: list[float], d: int) -> np.ndarray:
    """The difference equation written out, from rest (setpoint u[0] before sample 0)."""
    y = np.zeros(len(u))
    for k in range(len(u) - 1):
        acc = sum(ai * (y[k - i] if k - i >= 0 else 0.0) for i, ai in enumerate(a))
        acc += sum(bj * (u[k - d - j] if k - d - j >= 0 else u[0]) for j, bj in enumerate(b))
        y[k + 1] = acc
    return y


def _first(tau_s: float, gain: float) -> tuple[list[float], list[float]]:
    a = math.exp(-DT / tau_s)
    return [a], [gain * (1 - a)]


# --- definitions --------------------------------------------------------------------------------------------
def test_fit_percent_is_relative_to_the_deviation_from_the_mean():
    y = np.array([1.0, 2.0, 3.0, 4.0]) + 10.0  # an offset the fit must not reward
    y_hat = y + np.array([0.1, -0.1, 0.1, -0.1])
    dev = math.sqrt(sum((v - 12.5) ** 2 for v in y))  # |y - mean|, mean 12.5
    assert nrmse_fit_percent(y, y_hat) == pytest.approx(100 * (1 - 0.2 / dev))
    assert nrmse_fit_percent(y, np.full(4, 12.5)) == pytest.approx(0.0)  # the mean scores 0
    assert nrmse_fit_percent(y - 10.0, y_hat - 10.0) == pytest.approx(nrmse_fit_percent(y, y_hat))
    assert math.isnan(nrmse_fit_percent(np.ones(5), np.ones(5)))


@pytest.mark.parametrize("a, b, d", [([0.9], [0.08], 0), ([0.9], [0.08], 3),
                                     ([1.6, -0.64], [0.02, 0.016], 2)])
def test_a_loop_at_rest_at_its_steady_state_stays_there(a, b, d):
    """From rest: the velocity y0 before sample 0 and the setpoint u[0] held before it. At the steady state
    ``y0 = gain u0`` a constant setpoint moves nothing, whatever the order and the delay."""
    theta = np.r_[a, b]
    u0 = 0.5
    y0 = static_gain(theta, len(a)) * u0
    np.testing.assert_allclose(simulate(theta, len(a), d, np.full(200, u0), y0), y0, rtol=1e-12)
    # a step after rest: nothing moves before the delay has passed
    u = np.r_[np.full(10, u0), np.full(50, -u0)]
    y = simulate(theta, len(a), d, u, y0)
    np.testing.assert_allclose(y[:11 + d], y0, rtol=1e-12)
    assert y[-1] < y0


def test_overshoot_of_a_first_order_loop_is_zero():
    a, b = _first(0.4, 0.8)
    assert step_overshoot_percent(np.r_[a, b], 1, DT) == 0.0


# --- history before a block ---------------------------------------------------------------------------------
@pytest.mark.parametrize("a, b, d, hold", [([0.97], [0.027], 3, 30),
                                           ([1.77, -0.776], [0.0036, 0.0024], 3, 45)])
def test_a_block_from_the_middle_of_a_motion_starts_from_the_samples_before_it(a, b, d, hold):
    """Blocks cut from a noise-free flight, each simulated by the true model from the history before it,
    reproduce the flight: the history (oldest first) is where each block really starts."""
    u = _prbs(2000, 5, hold=hold)
    u[0] = 0.0
    y = _loop(u, a, b, d)
    blocks = split_blocks([u], [y], block_steps=100)
    assert len(blocks) == 20 and all(blk[2] is not None for blk in blocks[1:])
    seg = _Segments(tuple(blk[0] for blk in blocks), tuple(blk[1] for blk in blocks),
                    tuple(blk[2] for blk in blocks))
    r = seg.residual(np.r_[a, b], len(a), d)
    assert float(np.sqrt(np.mean(r ** 2))) < 0.06 * float(np.std(y))


def test_blocks_cover_the_segment_and_a_short_tail_joins_the_last_block():
    for n, stops in ((240, [100, 240]), (260, [100, 200, 260]), (300, [100, 200, 300])):
        u = np.arange(n, dtype=float)
        blocks = split_blocks([u], [u], block_steps=100)
        assert [blk[5] for blk in blocks] == stops, n
        assert [blk[4] for blk in blocks] == [0, *stops[:-1]]
        np.testing.assert_array_equal(np.concatenate([blk[0] for blk in blocks]), u)  # every sample once
        # the history before a block: the samples just before it, oldest first
        np.testing.assert_array_equal(blocks[1][2][0], u[100 - 24:100])


# --- excitation ---------------------------------------------------------------------------------------------
def test_excitation_threshold_just_below_and_just_above_the_default():
    a, b = _first(0.3, 0.9)
    for amp, excited in ((0.045, False), (0.055, True)):  # a PRBS of amplitude A has a deviation near A
        u = _prbs(1500, 2, amp=amp)
        y = _loop(u, a, b, 0)
        if excited:
            assert np.std(u) > 0.05
            fit = fit_axis([u], [y], dt=DT, max_order=1, max_delay_steps=0)
            assert fit.gain == pytest.approx(0.9, rel=1e-3)
        else:
            assert np.std(u) < 0.05
            with pytest.raises(NotExcitedError, match="not excited"):
                fit_axis([u], [y], dt=DT, max_order=1, max_delay_steps=0)


def test_a_log_that_does_not_excite_the_axis_is_left_out_of_its_fit():
    a, b = _first(0.3, 0.9)
    u = _prbs(1500, 3)
    rng = np.random.default_rng(0)
    quiet = np.full(1500, 0.2) + rng.normal(0, 0.002, 1500)  # hovering: the setpoint barely moves
    fit = fit_axis([u, quiet], [_loop(u, a, b, 0), 0.9 * quiet + rng.normal(0, 0.01, 1500)], dt=DT,
                   max_order=1, max_delay_steps=0, groups=[0, 1])
    assert set(fit.group_thetas) == {0}
    assert fit.gain == pytest.approx(0.9, rel=1e-3) and fit.samples == 1500


def test_the_mean_of_two_independent_logs_has_half_the_covariance_of_one():
    a, b = _first(0.3, 0.9)
    u = _prbs(1500, 4)
    y = _loop(u, a, b, 1) + np.random.default_rng(1).normal(0, 0.01, 1500)
    fit = fit_axis([u, u], [y, y], dt=DT, max_order=1, max_delay_steps=2, groups=[0, 1])
    np.testing.assert_allclose(fit.group_covariances[0], fit.group_covariances[1])
    np.testing.assert_allclose(fit.covariance, 0.5 * fit.group_covariances[0])


def test_a_simpler_structure_within_the_parsimony_margin_is_chosen():
    """A slow pole and a fast one (0.3 per sample, about a sample's lag) with a delay of one sample: the
    second order fits a little better on held-out data, by less than the 1 % margin; the first order with
    its delay is chosen."""
    p1, p2 = 0.97, 0.3
    a = [p1 + p2, -p1 * p2]
    u = _prbs(3000, 3, hold=40)
    y = _loop(u, a, [1 - sum(a), 0.0], 1) + np.random.default_rng(1).normal(0, 0.01, len(u))
    fit = fit_axis([u], [y], dt=DT, max_order=2, max_delay_steps=2)
    best = max(f for _, _, f in fit.candidates)
    assert fit.fit_percent < best <= fit.fit_percent + 1.0  # a more complex candidate is better, not enough
    assert fit.order == 1
    simpler = [(o, d) for o, d, f in fit.candidates if f >= best - 1.0]
    assert (fit.order, fit.delay_steps) == min(simpler)


# --- the initial state and the starts -----------------------------------------------------------------------
def test_a_spike_on_the_first_sample_of_each_segment_does_not_bias_the_fit():
    a, b = _first(0.3, 0.9)
    us, ys = [], []
    for s in range(6):
        u = _prbs(400, 10 + s, hold=50)
        y = _loop(u, a, b, 0) + np.random.default_rng(s).normal(0, 0.003, len(u))
        y[0] += 0.3  # a glitch as the log starts
        us.append(u)
        ys.append(y)
    theta = fit_structure(us, ys, order=1, delay_steps=0, dt=DT)
    assert static_gain(theta, 1) == pytest.approx(0.9, rel=0.01)
    assert time_constant_s(theta, 1, DT) == pytest.approx(0.3, rel=0.01)


def test_an_overshooting_loop_is_fitted_with_its_complex_poles():
    zeta, wn = 0.3, 3.0
    s = complex(-zeta * wn, wn * math.sqrt(1 - zeta ** 2))
    z = np.exp(s * DT)
    a = [2 * z.real, -abs(z) ** 2]
    b = [1.0 * (1 - sum(a)), 0.0]
    u = _prbs(3000, 7, hold=200)
    y = _loop(u, a, b, 0) + np.random.default_rng(7).normal(0, 0.005, len(u))
    theta = fit_structure([u], [y], order=2, delay_steps=0, dt=DT)
    poles = np.roots(np.r_[1.0, -theta[:2]])
    assert abs(poles[0].imag) > 0
    np.testing.assert_allclose(sorted(poles, key=lambda p: p.imag), sorted([z, z.conjugate()],
                                                                           key=lambda p: p.imag), atol=2e-3)


# --- confidence with coloured residuals ---------------------------------------------------------------------
def test_the_stated_spread_matches_the_spread_over_logs_with_coloured_noise():
    """White noise plus a slow drift (autocorrelation 0.99 per sample): 30 logs of one loop. The covariance
    of each estimate must account for the drift: its stated standard deviation is near the spread of the
    estimates (the white-noise formula understates it several times)."""
    a, b = _first(0.3, 0.9)
    u = _prbs(3000, 4, hold=40)
    clean = _loop(u, a, b, 0)
    est, sig = [], []
    for seed in range(30):
        rng = np.random.default_rng(200 + seed)
        drift = signal.lfilter([1.0], [1.0, -0.99], rng.normal(0, 0.00126, len(u)),
                               zi=[0.99 * rng.normal(0, 0.0089)])[0]
        y = clean + drift + rng.normal(0, 0.01, len(u))
        e = estimate_structure([u], [y], order=1, delay_steps=0, dt=DT)
        est.append(e.theta)
        sig.append(np.sqrt(np.diag(e.covariance)))
    ratio = np.mean(sig, axis=0) / np.std(est, axis=0)
    print(f"\nstated / observed standard deviation over 30 logs: {np.round(ratio, 2)}")
    assert np.all((ratio > 0.6) & (ratio < 1.6))


# --- plausibility -------------------------------------------------------------------------------------------
def test_a_pole_on_the_negative_real_axis_is_implausible_and_a_zero_outside_the_circle_unstable():
    p1, p2 = 0.95, -0.2
    a = [p1 + p2, -p1 * p2]
    theta = np.r_[a, 1.0 * (1 - sum(a)), 0.0]
    assert "negative real axis" in implausibility(theta, 2, DT)
    s = complex(-0.5 * 3.0, 3.0 * math.sqrt(0.75))
    z = np.exp(s * DT)
    a = [2 * z.real, -abs(z) ** 2]
    g = 1 - sum(a)
    assert implausibility(np.r_[a, 0.6 * g, 0.4 * g], 2, DT) is None  # zero at -2/3: inside
    assert "unstable" in implausibility(np.r_[a, -0.5 * g, 1.5 * g], 2, DT)  # zero at 3: outside


def test_a_time_constant_is_plausible_just_inside_the_search_and_not_at_its_bounds():
    for tau, plausible in ((0.95 * TAU_MAX_S, True), (0.995 * TAU_MAX_S, False), (3 * DT, True),
                           (0.505 * DT, False)):
        a, b = _first(tau, 0.9)
        why = implausibility(np.r_[a, b], 1, DT)
        assert (why is None) == plausible, (tau, why)
        if not plausible:
            assert "bound of the search" in why
