"""rrlqr.identify: output-error fits, order/delay selection, polytope, realization (pure numerics)."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from rrlqr import load_model_file
from rrlqr._layout import Layout, parse_state
from rrlqr.identify import (
    AxisStructure,
    FlightSeries,
    ImplausibleFitError,
    NotExcitedError,
    coefficient_polytope,
    confidence_polytope,
    estimate_structure,
    fit_axis,
    identify,
    implausibility,
    inside,
    realize,
    simulate,
    static_gain,
    time_constant_s,
)
from rrlqr.vehicles import vehicle_from_file

DT = 0.01


def _prbs(n, seed, hold=25, amp=0.5):
    rng = np.random.default_rng(seed)
    return np.repeat(rng.choice([-amp, amp], size=n // hold + 1), hold)[:n]


def _loop(u, a, b, d):
    """Reference simulation, written out: y_{k+1} = sum a_i y_{k-i} + sum b_j u_{k-d-j} (rest before 0)."""
    y = np.zeros(len(u))
    for k in range(len(u) - 1):
        acc = 0.0
        for i, ai in enumerate(a):
            acc += ai * (y[k - i] if k - i >= 0 else 0.0)
        for j, bj in enumerate(b):
            acc += bj * (u[k - d - j] if k - d - j >= 0 else u[0])
        y[k + 1] = acc
    return y


def test_simulate_matches_the_difference_equation():
    u = _prbs(400, 1)
    u[0] = 0.0
    for a, b, d in (([0.96], [0.03], 0), ([0.96], [0.03], 3), ([1.6, -0.64], [0.02, 0.01], 2)):
        np.testing.assert_allclose(simulate(np.r_[a, b], len(a), d, u, 0.0), _loop(u, a, b, d), atol=1e-12)


def test_first_order_with_delay_is_recovered_by_output_error():
    rng = np.random.default_rng(0)
    tau, k, d = 0.3, 0.8, 3
    a = math.exp(-DT / tau)
    u = _prbs(4000, 2)
    y = _loop(u, [a], [k * (1 - a)], d) + rng.normal(0, 0.01, len(u))  # measurement noise
    fit = fit_axis([u], [y], dt=DT, max_order=2, max_delay_steps=5, name="vn")
    print(f"\nfirst order: order {fit.order}, delay {fit.delay_steps}, gain {fit.gain:.4f} (true {k}), "
          f"tau {fit.time_constant_s:.4f} s (true {tau}), held-out fit {fit.fit_percent:.1f} %")
    assert (fit.order, fit.delay_steps) == (1, d)
    assert fit.gain == pytest.approx(k, rel=0.02)
    assert fit.time_constant_s == pytest.approx(tau, rel=0.03)
    assert fit.fit_percent > 90
    # every candidate was scored on held-out data; the chosen one is within the parsimony margin of the best
    assert fit.fit_percent >= max(f for _, _, f in fit.candidates) - 1.0


def test_second_order_loop_is_chosen_and_its_dominant_pole_found():
    p1, p2 = 0.985, 0.85  # a slow and a fast pole
    a = [p1 + p2, -p1 * p2]
    gain = 1.2
    b = [gain * (1 - sum(a)) * 0.7, gain * (1 - sum(a)) * 0.3]
    u = _prbs(6000, 3, hold=60)
    y = _loop(u, a, b, 1) + np.random.default_rng(1).normal(0, 0.002, len(u))
    fit = fit_axis([u], [y], dt=DT, max_order=2, max_delay_steps=3)
    print(f"\nsecond order: order {fit.order}, delay {fit.delay_steps}, gain {fit.gain:.4f}, "
          f"tau {fit.time_constant_s:.4f} s (true {-DT / math.log(p1):.4f}), fit {fit.fit_percent:.1f} %")
    assert fit.order == 2
    assert fit.gain == pytest.approx(gain, rel=0.03)
    assert fit.time_constant_s == pytest.approx(-DT / math.log(p1), rel=0.05)


def test_an_axis_without_excitation_is_refused_by_name():
    u = np.full(1000, 0.3)
    with pytest.raises(NotExcitedError, match="axis ve is not excited"):
        fit_axis([u], [u * 0.9], dt=DT, name="ve")


def test_realization_reproduces_the_per_axis_models():
    st = [AxisStructure("vn", 2, 2), AxisStructure("vd", 1, 1)]
    th_n = np.array([1.6, -0.64, 0.02, 0.01])
    th_d = np.array([0.95, 0.05])
    model, layout, weights = realize(st, np.r_[th_n, th_d], np.r_[th_n, th_d][None], dt=DT)
    assert layout.states[:4] == ("vn", "vd", "north", "down")
    assert set(layout.states[4:]) == {"vn[-1]", "sp_vn[-1]", "sp_vn[-2]", "sp_vn[-3]", "sp_vd[-1]"}
    u = np.column_stack([_prbs(300, 4), _prbs(300, 5)])
    u[0] = 0.0
    x = np.zeros(layout.n)
    v = []
    for k in range(len(u)):
        v.append(x[[0, 1]].copy())
        x = model.F0 @ x + model.G0 @ u[k]
    v = np.array(v)
    np.testing.assert_allclose(v[:, 0], _loop(u[:, 0], th_n[:2], th_n[2:], 2), atol=1e-12)
    np.testing.assert_allclose(v[:, 1], _loop(u[:, 1], th_d[:1], th_d[1:], 1), atol=1e-12)
    assert np.all(np.linalg.eigvalsh(weights.Q) > 0)


def test_polytope_hull_covers_exactly_and_the_reduction_inflates():
    rng = np.random.default_rng(7)
    E = rng.normal(size=(9, 2))
    full = coefficient_polytope(E, [slice(0, 2)], kind="hull", max_vertices=16)
    assert full.coverage == 1.0 and full.inflation == 1.0
    assert all(any(np.allclose(v, e) for e in E) for v in full.vertices)  # vertices are estimates
    small = coefficient_polytope(E, [slice(0, 2)], kind="hull", max_vertices=3)
    assert len(small.vertices) == 3 and small.coverage == 1.0 and small.inflation >= 1.0
    assert small.reduction
    box = coefficient_polytope(E, [slice(0, 1), slice(1, 2)], kind="box")
    np.testing.assert_allclose(box.vertices.min(axis=0), E.min(axis=0))
    np.testing.assert_allclose(box.vertices.max(axis=0), E.max(axis=0))
    assert box.coverage == 1.0  # per axis: the axes share the vertex index
    assert not inside(E.max(axis=0) + 1.0, full.vertices)


def _series(tau, gain, seed, axes=(0, 1, 2, 3)):
    t = np.arange(0, 40, DT)
    sp = np.zeros((len(t), 4))
    rates = np.zeros((len(t), 4))
    for c in axes:
        a = math.exp(-DT / tau[c])
        sp[:, c] = _prbs(len(t), seed + c)
        rates[:, c] = _loop(sp[:, c], [a], [gain[c] * (1 - a)], 0)
    return FlightSeries(t, sp, rates[:, :3], np.zeros((len(t), 3)), np.zeros(len(t)),
                        np.ones(len(t), bool), rates[:, 3], source=f"s{seed}")


def test_identify_builds_the_polytope_of_several_sources(tmp_path):
    taus = [np.array([0.3, 0.35, 0.2, 0.25]) * m for m in (0.8, 1.0, 1.3)]
    gains = [np.full(4, g) for g in (0.9, 1.1, 1.0)]
    res = identify([_series(t, g, 10 * i) for i, (t, g) in enumerate(zip(taus, gains, strict=True))],
                   dt=DT, max_order=1, max_delay_steps=1)
    assert res.layout == Layout.default() and res.model.V >= 3  # each estimate with its (small) region
    for c, axis in enumerate(("vn", "ve", "vd", "yaw_rate")):
        r = res.axes[axis]
        assert r.gain_range[0] == pytest.approx(0.9, rel=1e-3)
        assert r.gain_range[1] == pytest.approx(1.1, rel=1e-3)
        assert r.time_constant_range_s[0] == pytest.approx(taus[0][c], rel=1e-3)
        assert r.time_constant_range_s[1] == pytest.approx(taus[2][c], rel=1e-3)
    assert res.polytope.coverage == 1.0
    path = tmp_path / "m.json"
    path.write_text(json.dumps(res.model_file()))
    mf = load_model_file(path)
    assert mf.states == Layout.default().states
    section = json.loads(path.read_text())["identification"]["axes"]["vn"]
    assert set(section) >= {"order", "delay_steps", "nominal", "range", "fit_percent", "samples"}
    from_file, direct = vehicle_from_file(path), res.vehicle()
    assert from_file.layout == direct.layout
    np.testing.assert_array_equal(from_file.model.F0, direct.model.F0)
    np.testing.assert_array_equal(from_file.model.G, direct.model.G)


def test_axes_not_asked_for_explicitly_are_refused_when_not_excited():
    s = _series(np.full(4, 0.3), np.ones(4), 1, axes=(2,))
    res = identify([s], dt=DT, max_order=1, max_delay_steps=0)
    assert list(res.axes) == ["vd"] and set(res.refused) == {"vn", "ve", "yaw_rate"}
    assert res.layout.states == ("vd", "down")
    with pytest.raises(NotExcitedError, match="axis vn"):
        identify([s], dt=DT, axes=["vn", "vd"])


def test_layout_vocabulary_and_errors():
    assert parse_state("sp_vd[-3]").kind == "setpoint" and parse_state("vn[-2]").lag == 2
    with pytest.raises(ValueError, match="'airspeed'"):
        Layout(("vn", "airspeed"), ("sp_vn",))
    with pytest.raises(ValueError, match="needs the velocity state 've'"):
        Layout(("vn", "east"), ("sp_vn",))
    with pytest.raises(ValueError, match="needs the input sp_vd"):
        Layout(("vn", "sp_vd[-1]"), ("sp_vn",))


def test_identify_imports_no_io_stack():
    code = ("import sys, rrlqr.identify\n"
            "print(','.join(m for m in ('pymavlink', 'asyncio', 'pyulog', 'matplotlib', 'offboard') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_static_gain_and_time_constant_definitions():
    a = math.exp(-DT / 0.4)
    assert static_gain(np.array([a, 0.7 * (1 - a)]), 1) == pytest.approx(0.7)
    assert time_constant_s(np.array([a, 0.1]), 1, DT) == pytest.approx(0.4)


# --- second order with complex poles, plausibility, estimated uncertainty ---------------------------------
def _underdamped(zeta, wn, gain, dt=DT):
    """Coefficients of the discrete loop with the poles exp(s dt) of s^2 + 2 zeta wn s + wn^2, no zero."""
    s = complex(-zeta * wn, wn * math.sqrt(1 - zeta ** 2))
    z = np.exp(s * dt)
    a = [2 * z.real, -abs(z) ** 2]
    return a, [gain * (1 - sum(a)), 0.0]


def test_an_underdamped_loop_with_delay_is_recovered_with_its_overshoot():
    zeta, wn, gain, d = 0.5, 1.5, 1.0, 4  # about the overshooting velocity loop of the issue
    a, b = _underdamped(zeta, wn, gain)
    u = _prbs(6000, 11, hold=300)
    y = _loop(u, a, b, d) + np.random.default_rng(2).normal(0, 0.01, len(u))
    fit = fit_axis([u], [y], dt=DT, max_order=2, max_delay_steps=6, name="vn")
    step = _loop(np.r_[0.0, np.ones(3000)], a, b, 0)
    true_overshoot = 100 * (step.max() - gain) / gain  # of the true difference equation, simulated
    print(f"\nunderdamped: order {fit.order}, delay {fit.delay_steps}, gain {fit.gain:.4f}, damping "
          f"{fit.damping:.4f} (true {zeta}), natural frequency {fit.natural_frequency_rad_s:.4f} rad/s "
          f"(true {wn}), overshoot {fit.overshoot_percent:.2f} % (true {true_overshoot:.2f} %), held-out fit "
          f"{fit.fit_percent:.1f} %")
    assert (fit.order, fit.delay_steps) == (2, d)
    assert fit.gain == pytest.approx(gain, rel=0.02)
    assert fit.damping == pytest.approx(zeta, rel=0.03)
    assert fit.natural_frequency_rad_s == pytest.approx(wn, rel=0.03)
    assert fit.overshoot_percent == pytest.approx(true_overshoot, abs=1.5)
    # the continuous-time formula for the overshoot, exp(-pi zeta / sqrt(1 - zeta^2)), agrees
    formula = 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2))
    assert true_overshoot == pytest.approx(formula, abs=0.5)


def _axis_series(columns, seed, duration_s=60.0, hold=150, noise=0.01):
    """A log whose axes (column -> (a, b, delay)) respond to PRBS setpoints, with white measurement noise."""
    t = np.arange(0, duration_s, DT)
    sp, rates = np.zeros((len(t), 4)), np.zeros((len(t), 4))
    rng = np.random.default_rng(seed + 1000)
    for c, (a, b, d) in columns.items():
        sp[:, c] = _prbs(len(t), seed + c, hold=hold)
        rates[:, c] = _loop(sp[:, c], a, b, d) + rng.normal(0, noise, len(t))
    return FlightSeries(t, sp, rates[:, :3], np.zeros((len(t), 3)), np.zeros(len(t)), np.ones(len(t), bool),
                        rates[:, 3], source=f"log{seed}")


def test_identify_reports_complex_poles_and_compares_north_and_east(tmp_path):
    a, b = _underdamped(0.5, 2.0, 1.0)
    a_e, b_e = _underdamped(0.5, 2.0, 1.1)  # east answers 10 % more
    res = identify([_axis_series({0: (a, b, 2), 1: (a_e, b_e, 2)}, 1)], dt=DT, axes=["vn", "ve"],
                   max_delay_steps=3)
    vn, ve = res.axes["vn"], res.axes["ve"]
    assert vn.complex_poles and ve.complex_poles
    assert vn.damping == pytest.approx(0.5, rel=0.05)
    assert vn.natural_frequency_rad_s == pytest.approx(2, rel=0.05)
    (note,) = [n for n in res.notes if n.startswith("vn vs ve")]
    pct = 100 * abs(vn.gain - ve.gain) / max(vn.gain, ve.gain)
    print(f"\n{note}")
    assert f"({pct:.1f} %)" in note and pct == pytest.approx(100 * 0.1 / 1.1, abs=1.5)
    entry = res.section()["axes"]["vn"]["nominal"]
    assert entry["damping"] == pytest.approx(vn.damping) and entry["overshoot_percent"] > 10
    assert "natural frequency" in vn.describe()


def test_implausible_axes_are_refused_with_the_reason():
    rng = np.random.default_rng(5)
    a = math.exp(-DT / 0.3)
    t = np.arange(0, 40, DT)
    sp = np.zeros((len(t), 4))
    rates = np.zeros((len(t), 4))
    sp[:, 0] = _prbs(len(t), 1)
    rates[:, 0] = _loop(sp[:, 0], [a], [-0.9 * (1 - a)], 0)  # a loop that answers the wrong way
    sp[:, 1] = _prbs(len(t), 2)
    rates[:, 1] = _loop(sp[:, 1], [a], [0.9 * (1 - a)], 0) + rng.normal(0, 0.5, len(t))  # mostly noise
    sp[:, 2] = _prbs(len(t), 3)
    rates[:, 2] = _loop(sp[:, 2], [a], [0.9 * (1 - a)], 0) + rng.normal(0, 0.01, len(t))
    s = FlightSeries(t, sp, rates[:, :3], np.zeros((len(t), 3)), np.zeros(len(t)), np.ones(len(t), bool),
                     rates[:, 3])
    res = identify([s], dt=DT, max_order=1, max_delay_steps=1)
    assert list(res.axes) == ["vd"]
    assert "static gain" in res.refused["vn"] and "not positive" in res.refused["vn"]
    assert "below the floor 50 %" in res.refused["ve"]
    assert "\n" not in res.refused["vn"] + res.refused["ve"]
    lowered = identify([s], dt=DT, max_order=1, max_delay_steps=1, axes=["ve"], min_fit_percent=-100)
    assert "ve" in lowered.axes
    with pytest.raises(ImplausibleFitError, match=r"axis vn .*static gain"):
        identify([s], dt=DT, max_order=1, max_delay_steps=1, axes=["vn", "vd"])
    # the definitions: a time constant at the bound of the search, damping at its bound
    assert "bound of the search" in implausibility(np.array([math.exp(-DT / 25.0), 0.01]), 1, DT)
    a2, b2 = _underdamped(0.02, 3.0, 1.0)
    assert "damping" in implausibility(np.r_[a2, b2], 2, DT)
    a3, b3 = _underdamped(0.5, 3.0, 1.0)
    assert implausibility(np.r_[a3, b3], 2, DT) is None


def test_confidence_polytope_covers_the_truth_at_the_stated_level():
    """Over many noise seeds, the truth lies in the polytope of one estimate about as often as stated."""
    a_true = math.exp(-DT / 0.3)
    truth = np.array([a_true, 0.9 * (1 - a_true)])
    u = _prbs(1500, 4, hold=40)
    clean = _loop(u, truth[:1], truth[1:], 2)
    hits = {0.95: 0, 0.68: 0}
    seeds = 100
    for seed in range(seeds):
        y = clean + np.random.default_rng(100 + seed).normal(0, 0.02, len(u))
        est = estimate_structure([u], [y], order=1, delay_steps=2, dt=DT)
        for level in hits:
            poly = confidence_polytope([est.theta[None]], [est.covariance[None]], [1], dt=DT,
                                       confidence=level)
            assert len(poly.vertices) == 4 and not poly.clipped
            hits[level] += inside(truth, poly.vertices)
    print(f"\ncoverage over {seeds} seeds: "
          + ", ".join(f"{int(100 * k)} % -> {v} %" for k, v in hits.items()))
    # binomial spread over 100 seeds: about 2.2 points at 95 %, 4.7 points at 68 %
    assert 89 <= hits[0.95] <= 99
    assert 56 <= hits[0.68] <= 80


def test_one_estimate_gives_a_polytope_of_its_confidence_region():
    a = math.exp(-DT / 0.3)
    res = identify([_axis_series({0: ([a], [0.9 * (1 - a)], 1)}, 3, duration_s=30)], dt=DT, axes=["vn"])
    r = res.axes["vn"]
    assert res.model.V > 1 and len(r.estimates) == 1
    assert r.gain_range[0] < r.gain < r.gain_range[1]
    assert r.time_constant_range_s[0] < r.time_constant_s < r.time_constant_range_s[1]
    assert r.gain_sigma > 0 and r.estimate_sigmas[0][0] == pytest.approx(r.gain_sigma, rel=1e-6)
    section = res.section()["polytope"]
    assert section["covers"].startswith("95 % confidence region (per axis) of 1 estimate(s) (covariance of "
                                        "the fit)")
    assert section["confidence"] == 0.95 and "vn" in section["construction"]
    # declared variation widens it by the multipliers
    wide = identify([_axis_series({0: ([a], [0.9 * (1 - a)], 1)}, 3, duration_s=30)], dt=DT, axes=["vn"],
                    gain_range=(0.8, 1.2), tau_range=(0.8, 1.25))
    w = wide.axes["vn"]
    assert w.gain_range[0] <= 0.8 * r.gain_range[0] * 1.001
    assert w.gain_range[1] >= 1.2 * r.gain_range[1] * 0.999
    assert w.time_constant_range_s[1] >= 1.25 * r.time_constant_s
    assert "declared gain x[0.8, 1.2] plus declared time constant x[0.8, 1.25]" in wide.polytope.description


def test_many_estimates_are_covered_under_the_cap():
    rng = np.random.default_rng(3)
    S = 98
    base = np.r_[_underdamped(0.5, 3.0, 1.0)[0], _underdamped(0.5, 3.0, 1.0)[1]]
    E = base + rng.normal(0, 1, (S, 4)) * np.array([2e-5, 2e-5, 2e-6, 2e-6])  # gains within a few %
    C = np.array([np.diag([1e-11, 1e-11, 1e-13, 1e-13])] * S)
    for kind in ("hull", "box"):
        poly = confidence_polytope([E, E[::-1]], [C, C], [2, 2], dt=DT, kind=kind, max_vertices=16,
                                   names=["vn", "ve"])
        assert len(poly.vertices) <= 16 and poly.covered.all() and len(poly.covered) == 2 * S
        assert "outer approximation" in poly.description
        # a smaller cap: a simplex in principal coordinates, still covering
        small = confidence_polytope([E], [C], [2], dt=DT, kind=kind, max_vertices=5)
        assert len(small.vertices) == 5 and small.covered.all() and "simplex" in small.description
    # the points-only polytope no longer fails when the kept vertices do not span the estimates
    pts = rng.normal(size=(98, 6))
    fit = coefficient_polytope(pts, [slice(0, 2), slice(2, 4), slice(4, 6)], max_vertices=16)
    assert len(fit.vertices) <= 16 and fit.coverage == 1.0
    with pytest.raises(ValueError, match="max_vertices must be at least 5"):
        identify([_axis_series({0: ([0.97], [0.03], 0)}, 1, duration_s=20)], dt=DT, max_vertices=4)


def test_vertices_stay_stable_with_a_positive_gain():
    a = math.exp(-DT / 15.0)  # a slow loop, poorly determined: its region crosses the unit circle
    theta = np.array([a, 1.0 * (1 - a)])
    cov = np.diag([(0.5 * (1 - a)) ** 2, (0.8 * (1 - a)) ** 2])
    poly = confidence_polytope([theta[None]], [cov[None]], [1], dt=DT, names=["vd"])
    assert poly.clipped.startswith("vd: ") and "clipped" in poly.description
    for v in poly.vertices:
        assert abs(v[0]) < 1 and static_gain(v, 1) > 0


def test_physical_coordinates_map_back_to_the_coefficients():
    from rrlqr.identify._polytope import coefficients, physical

    rng = np.random.default_rng(8)
    for _ in range(50):
        zeta, wn, gain = rng.uniform(0.1, 2.0), rng.uniform(0.5, 20.0), rng.uniform(0.3, 3.0)
        if zeta < 1:
            a, b = _underdamped(zeta, wn, gain)
        else:  # two real poles
            p1, p2 = np.exp(-DT * wn * (zeta + np.array([-1, 1]) * math.sqrt(zeta ** 2 - 1)))
            a, b = [p1 + p2, -p1 * p2], [gain * (1 - p1 - p2 + p1 * p2), 0.0]
        b = [b[0] / 1.3, 0.3 * b[0] / 1.3]  # a zero inside the unit circle, same static gain
        theta = np.r_[a, b]
        np.testing.assert_allclose(coefficients(physical(theta, 2, DT), 2, DT), theta, rtol=1e-7, atol=1e-12)
        # any point of those coordinates is a stable loop with a positive gain
        phi = physical(theta, 2, DT) + rng.normal(0, 2.0, 4)
        back = coefficients(phi, 2, DT)
        assert np.all(np.abs(np.roots(np.r_[1.0, -back[:2]])) < 1) and static_gain(back, 2) > 0
    theta1 = np.array([math.exp(-DT / 0.4), 0.8 * (1 - math.exp(-DT / 0.4))])
    np.testing.assert_allclose(physical(theta1, 1, DT), [math.log(1 / 0.4), math.log(0.8)])
