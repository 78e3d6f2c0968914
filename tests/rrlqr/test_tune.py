"""The tuner: its criterion is the controller's flight, its choice is the best that may fly."""

import numpy as np
import pytest
from delayed_axis import delayed_axis

from rrlqr import (
    DEFAULT_REQUIREMENTS,
    MarginRequirements,
    UnsafeGainError,
    Weights,
    design,
    nominal_lqr,
    require_margins,
    stability_margins,
    vehicles,
)
from rrlqr.tuning import Knobs, TuneGrid, default_trajectory, polytope_points, tracking_criterion, tune
from rrlqr.vehicles import Layout, VehicleModel

SMALL = TuneGrid(mu_relative=(1e-2, 1.0), q_position_scale=(0.3, 3.0, 30.0), q_velocity_scale=(0.3, 3.0),
                 refine=1, centres=2)


def _flown_by_the_controller(vehicle, K, alpha, limits=None):
    """RMS position error (m) and limited steps of offboard's TrackingController on the linear model frozen
    at ``alpha``."""
    from offboard import TrackingController

    traj = default_trajectory()
    ctl = TrackingController(vehicle, K, traj, limits=limits)
    F, G = vehicle.model.matrices(alpha)
    s = ctl.reference_state(0.0)
    errors, limited = [], 0
    for k in range(round(traj.duration_s / vehicle.dt) + 1):
        out = ctl.update(k * vehicle.dt, s)
        errors.append(out.position_error_m)
        limited += out.saturated and k < round(traj.duration_s / vehicle.dt)
        s = F @ s + G @ vehicle.input_from_setpoint(out.setpoint.as_array())
    return float(np.sqrt(np.mean(np.square(errors)))), limited


@pytest.mark.parametrize(("mu", "limits"), [(1e10, None), (0.01, None), (1e-3, (1.55, 0.02, 0.01))])
def test_the_criterion_is_the_tracking_controllers_flight(mu, limits):
    """Also with limits that bind (the feed-forward peaks at 1.48 m/s; vertical and yaw feedback clipped)."""
    from rrlqr._tune import _flight, _simulate
    from rrlqr.tuning import SetpointLimits

    v = vehicles.px4()
    K = design(v.model, Weights(np.asarray(v.weights.Q) * 100, v.weights.R, v.weights.P0), form="closed",
               mu=mu, method="doubling").K
    alpha = polytope_points(v.model.V, 2, seed=5)[[0, 2, 4, 5]]
    lim = None if limits is None else SetpointLimits(*limits)
    crit = tracking_criterion(v, K, alpha=alpha, limits=lim)
    flown = [_flown_by_the_controller(v, K, a, lim) for a in alpha]
    np.testing.assert_allclose(crit, [f[0] for f in flown], rtol=1e-9)
    _, sat = _simulate(_flight(v, default_trajectory(), alpha, lim or SetpointLimits()), K[None])
    np.testing.assert_array_equal(sat[0], [f[1] for f in flown])
    assert (sat[0].max() > 100) == (limits is not None)  # the limits bind: the test sees the clipping


def test_the_batched_designs_are_the_librarys():
    from rrlqr._tune import _batched_gains

    v = vehicles.px4()
    rows = [4, 5, 6, 7]
    knobs = [Knobs(0.3, 3.0, 0.5, 2.0), Knobs(30.0, 0.5, 2.0, 1.0, beta=1.5)]
    w = [k.weights(v.weights, rows) for k in knobs]
    Q, R = np.array([x.Q for x in w]), np.array([x.R for x in w])
    mu, beta = np.array([k.mu for k in knobs]), np.array([k.beta or 2.0 for k in knobs])
    for form in ("closed", "block"):
        K, ok = _batched_gains(v.model, Q, R, form, mu, beta)
        assert ok.all()
        for i, k in enumerate(knobs):
            ref = design(v.model, w[i], form=form, mu=k.mu, beta=k.beta or 2.0 if form == "block" else None,
                         method="doubling").K
            np.testing.assert_allclose(K[i], ref, rtol=1e-8, atol=1e-10)
    K, ok = _batched_gains(v.model, Q, R, "lqr", mu, beta)
    for i in range(len(knobs)):
        np.testing.assert_allclose(K[i], nominal_lqr(v.model, w[i]), rtol=1e-8, atol=1e-10)


def test_the_choice_is_feasible_and_no_worse_than_any_feasible_candidate():
    v = vehicles.px4()
    r = tune(v, grid=SMALL, samples=4)
    chosen = r.candidates[r.chosen]
    assert chosen.feasible and chosen.points_flown == r.points == 8
    assert r.margins.failures(r.requirements) == []
    feasible = [c for c in r.candidates if c.feasible]
    assert len(feasible) > 5 and any(c.stage == "grid" for c in feasible)
    assert all(chosen.criterion_m <= c.criterion_m for c in feasible)
    assert r.criterion_m == pytest.approx(chosen.criterion_m, rel=1e-5)  # float32 search, float64 report
    # independently: the lower bounds are bounds, and the full criterion of a few others is no better
    alpha = polytope_points(v.model.V, 4)
    for c in sorted(feasible, key=lambda c: c.criterion_m)[1:4]:
        K = design(v.model, c.knobs.weights(v.weights, [4, 5, 6, 7]), form="closed", mu=c.knobs.mu,
                   method="doubling").K
        full = tracking_criterion(v, K, alpha=alpha).max()
        assert full >= c.criterion_m * (1 - 1e-5) and full >= r.criterion_m * (1 - 1e-9)
    # the tuned vehicle reproduces the gain
    tv = r.vehicle()
    np.testing.assert_allclose(design(tv.model, tv.weights, form=tv.form, mu=tv.mu, method="doubling").K, r.K)
    assert tracking_criterion(tv, r.K, samples=4).max() == pytest.approx(r.criterion_m, rel=1e-12)


def _delayed_axis_vehicle(delay=3, dt=0.01, tau=0.3):
    """One axis with ``delay`` periods of setpoint delay, uncertain gain +-20 %: its delay is in the model."""
    n = 2 + delay
    model = delayed_axis(delay, dt, tau, gain_spread=0.2)
    layout = Layout(("vn", "north", *(f"sp_vn[-{j}]" for j in range(1, delay + 1))), ("sp_vn",))
    weights = Weights(np.diag([1.0, 40.0] + [1e-6] * delay) * dt, np.eye(1) * dt, np.eye(n))
    return VehicleModel("delayed", model, weights, "closed", 1.0, None, "m/s", np.ones(1), "test", layout)


def test_the_greedy_lqr_on_a_model_with_its_delay_is_refused_by_the_delay_margin():
    v = _delayed_axis_vehicle()
    grid = TuneGrid(q_position_scale=(1.0, 10.0, 100.0, 1e3, 1e4, 1e5), q_velocity_scale=(1.0,), refine=0)
    r = tune(v, design="lqr", grid=grid, samples=2, requirements=DEFAULT_REQUIREMENTS)  # the floor
    by_scale = {c.knobs.q_position_scale: c for c in r.candidates if c.stage == "grid"}
    greedy = by_scale[1e4]
    # the linear check rewards the greedy gain (it knows the delay exactly) ...
    assert greedy.screen_radius < r.margins.spectral_radius < 1.0 and greedy.criterion_m < r.criterion_m
    assert greedy.position_gain_1_s > 2 * r.candidates[r.chosen].position_gain_1_s
    # ... and the delay margin, alone, refuses it
    assert not greedy.feasible and greedy.reason.startswith("delay margin 0 control period(s) below 2")
    assert "gain margin" not in greedy.reason
    assert not by_scale[1e5].feasible and "delay margin" in by_scale[1e5].reason
    assert r.margins.delay_margin_steps >= 2 and r.margins.gain_margin >= 2
    assert all(not c.feasible for c in r.candidates if c.criterion_m < r.criterion_m)


def test_no_feasible_candidate_is_one_line_naming_the_best():
    v = vehicles.px4()
    grid = TuneGrid(mu_relative=(1e-2,), q_position_scale=(300.0,), q_velocity_scale=(0.1,), refine=0)
    with pytest.raises(UnsafeGainError, match=r"^no closed candidate of 2 meets the requirements; the best "):
        tune(v, grid=grid, samples=0, requirements=MarginRequirements(gain_margin=1000.0))


def test_the_built_in_px4_knobs_track_better_than_the_untuned_lqr_and_may_fly():
    """The issue's set-up: the 12 s figure-8 on each vertex and 20 seeded simplex points."""
    v = vehicles.px4()
    K = design(v.model, v.weights, form=v.form, mu=v.mu, beta=v.beta, method="doubling").K
    untuned = Weights(np.diag([1.0] * 4 + [40.0] * 4) * v.dt, np.eye(4) * v.dt, np.eye(8))  # the former px4
    mine = tracking_criterion(v, K).max()
    lqr = tracking_criterion(v, nominal_lqr(v.model, untuned)).max()
    print(f"px4 built-in: worst RMS {mine:.4f} m, nominal LQR with the untuned weights {lqr:.4f} m")
    assert mine <= lqr
    m = require_margins(v.model, K)
    assert m.gain_margin >= 2 and m.delay_margin_steps >= 2


def test_bad_arguments_are_one_line_value_errors():
    v = vehicles.px4()
    with pytest.raises(ValueError, match="design must be one of"):
        tune(v, design="greedy")
    with pytest.raises(ValueError, match="grid beta values must be > 1"):
        TuneGrid(beta=(1.0,))
    with pytest.raises(ValueError, match="samples must be a whole number"):
        polytope_points(4, -1)
    from rrlqr.tuning import SetpointLimits

    with pytest.raises(ValueError, match="needs horizontal speed setpoints up to"):
        tune(v, limits=SetpointLimits(horizontal_speed_m_s=0.5), grid=SMALL, samples=0)
    assert stability_margins(v.model, np.zeros((4, 8))).spectral_radius == pytest.approx(1.0)


def test_the_tuner_aims_for_a_delay_margin_in_seconds_above_the_floor():
    from rrlqr import DEFAULT_REQUIREMENTS as floor
    from rrlqr import TUNING_DELAY_S, tuning_requirements

    assert tuning_requirements(0.01).delay_margin_steps == round(TUNING_DELAY_S / 0.01) == 15
    assert tuning_requirements(0.02).delay_margin_steps == 8  # whole periods, rounded up
    assert tuning_requirements(0.2).delay_margin_steps == floor.delay_margin_steps  # never below the floor
    r = tune(vehicles.px4(), grid=SMALL, samples=0)
    assert r.requirements.delay_margin_steps == 15 and r.margins.delay_margin_steps >= 15
