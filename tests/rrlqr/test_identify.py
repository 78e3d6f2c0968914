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
    NotExcitedError,
    coefficient_polytope,
    fit_axis,
    identify,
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
    assert res.layout == Layout.default() and res.model.V == 3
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
