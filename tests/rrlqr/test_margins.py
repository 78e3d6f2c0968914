"""Margins of a gain over the polytope, against independent computations (polynomial roots, direct
evaluation of the sensitivity) and against the properties a user relies on."""

import numpy as np
import pytest
from delayed_axis import delayed_axis

from rrlqr import (
    MarginRequirements,
    PolytopicModel,
    UnsafeGainError,
    Weights,
    design,
    nominal_lqr,
    position_gains,
    require_margins,
    stability_margins,
    vehicles,
)


def _scalar(a: float, b: float, da: float = 0.0, db: float = 0.0) -> PolytopicModel:
    F = [np.array([[da]]), np.array([[-da]])]
    G = [np.array([[db]]), np.array([[-db]])]
    return PolytopicModel(np.array([[a]]), np.array([[b]]), F, G, dt=0.01)


def _delay_radius(a: float, b: float, k: float, d: int) -> float:
    # characteristic polynomial of x+ = a x + b k x_{-d}: z^d (z - a) - b k
    poly = np.zeros(d + 2)
    poly[0], poly[1] = 1.0, -a
    poly[-1] -= b * k
    return float(np.abs(np.roots(poly)).max())


def test_scalar_integrator_gain_margin_is_the_analytic_interval():
    # x+ = x + u, u = -0.5 x scaled by c: pole 1 - 0.5 c, stable for 0 < c < 4
    m = stability_margins(_scalar(1.0, 1.0), [[-0.5]], max_gain=10.0)
    assert m.stable
    assert m.gain_margin_high == pytest.approx(4.0, rel=2e-3)
    assert m.gain_margin_low == pytest.approx(0.1)  # stable down to the search bound (c -> 0+ is stable)
    assert m.gain_margin == pytest.approx(4.0, rel=2e-3)


def test_delay_margin_matches_the_characteristic_roots():
    for k in (-0.3, -0.5, -0.9):
        m = stability_margins(_scalar(1.0, 1.0), [[k]], max_delay_steps=8)
        expected = -1
        for d in range(0, 9):
            if _delay_radius(1.0, 1.0, k, d) < 1.0:
                expected = d
            else:
                break
        assert m.delay_margin_steps == expected


def test_sensitivity_peaks_match_direct_evaluation():
    a, b, k = 0.95, 0.5, -0.8
    m = stability_margins(_scalar(a, b), [[k]], frequencies=2000)
    z = np.exp(1j * np.linspace(0.0, np.pi, 20001))
    L = -k * b / (z - a)
    S = 1.0 / (1.0 + L)
    assert m.sensitivity_peak == pytest.approx(np.abs(S).max(), rel=1e-3)
    assert m.complementary_peak == pytest.approx(np.abs(1.0 - S).max(), rel=1e-3)


def test_worst_vertex_is_named_and_unstable_gain_refused():
    model = _scalar(1.0, 1.0, db=0.6)  # vertex input gains 1.6 and 0.4
    K = [[-1.5]]  # vertex 1: 1 - 2.4 = -1.4, unstable; vertex 2: 1 - 0.6, stable
    m = stability_margins(model, K)
    assert not m.stable
    assert m.spectral_radius == pytest.approx(1.4)
    assert m.worst_point == "vertex 1 of 2"
    with pytest.raises(UnsafeGainError, match=r"spectral radius 1\.4000 at vertex 1 of 2"):
        require_margins(model, K)


def test_requirements_fail_with_the_margin_named():
    model = _scalar(1.0, 1.0)
    K = [[-1.2]]  # pole -0.2; high factor 1/0.6 = 1.67
    m = stability_margins(model, K)
    assert m.stable
    failed = m.failures(MarginRequirements(gain_margin=2.0, delay_margin_steps=0))
    assert len(failed) == 1 and failed[0].startswith("gain margin 1.67 below 2")
    assert m.failures(MarginRequirements(gain_margin=1.5, delay_margin_steps=0)) == []
    assert any("delay margin" in f for f in m.failures(MarginRequirements(gain_margin=1.0,
                                                                             delay_margin_steps=3)))


def test_a_gain_that_leans_on_the_known_delay_has_a_small_delay_margin():
    # the model knows its 3-step delay exactly: the nominal LQR with a heavy position weight uses it
    # (position gain far above what the loop's bandwidth supports) while the spectral radius still falls
    model = delayed_axis(3)
    n = model.n

    def lqr(q_position: float) -> np.ndarray:
        Q = np.diag([1.0, q_position] + [1e-6] * (n - 2)) * 0.01
        return nominal_lqr(model, Weights(Q, np.eye(1) * 0.01, np.eye(n)))

    gentle, greedy = lqr(40.0), lqr(4e5)
    m_gentle = stability_margins(model, gentle)
    m_greedy = stability_margins(model, greedy)
    assert m_gentle.stable and m_greedy.stable
    assert -greedy[0, 1] > 10 * -gentle[0, 1]
    assert m_gentle.delay_margin_steps >= 2
    assert m_greedy.delay_margin_steps < m_gentle.delay_margin_steps
    assert m_greedy.failures()  # the default requirements refuse it


def test_px4_default_design_meets_the_default_requirements():
    v = vehicles.px4()
    K = design(v.model, v.weights, form=v.form, mu=v.mu, method="doubling").K
    m = require_margins(v.model, K)
    assert m.gain_margin >= 2 and m.delay_margin_steps >= 2
    g = position_gains(K, v.layout.states, v.layout.inputs)
    assert set(g) == {"vn", "ve", "vd", "yaw_rate"}
    assert all(val > 0 for val in g.values())
    assert m.as_dict()["delay_margin_s"] == pytest.approx(m.delay_margin_steps * 0.01)


def test_a_large_mu_against_q_is_warned_and_a_small_one_is_not():
    from rrlqr import feedback_warnings

    v = vehicles.px4()
    lay = v.layout
    K_big = design(v.model, v.weights, form="closed", mu=1e10, method="doubling").K
    K_small = design(v.model, v.weights, form="closed", mu=0.01, method="doubling").K
    warned = feedback_warnings(v.model, v.weights, K_big, lay.states, lay.inputs, mu=1e10)
    assert len(warned) >= 2 and "mu = 1e+10 is large against Q" in warned[0]
    assert feedback_warnings(v.model, v.weights, K_small, lay.states, lay.inputs, mu=0.01) == []
