"""Online regulation's pure half: recursive identification, the re-design on the current polytope and the
safe switch (rrlqr.online). Numbers come from the simulated truth, from the estimator's own covariance, or
from an independent margin computation."""

import numpy as np
import pytest

from rrlqr import DEFAULT_REQUIREMENTS, MarginRequirements, design, stability_margins, tuning_requirements
from rrlqr.identify import AxisStructure, coefficients_of, realize, static_gain, with_coefficients
from rrlqr.online import GainBlend, OnlineDesigner, OnlineSettings, RecursiveEstimator, axis_structures
from rrlqr.vehicles import px4, quadrotor

DT = 0.01


def _simulate(thetas, structures, u, noise, rng):
    """Velocities of decoupled axes ``v_{k+1} = a v_k [+ a2 v_{k-1}] + b1 u_{k-d} [+ b2 u_{k-d-1}] + w_k``,
    ``w`` white of standard deviation ``noise`` (a disturbance entering the loop, the case in which least
    squares is consistent): ``(K, A)``."""
    K, A = u.shape
    v = np.zeros((K, A))
    w = noise * rng.normal(size=(K, A))
    for a, (th, st) in enumerate(zip(thetas, structures, strict=True)):
        o, d = st.order, st.delay_steps
        for k in range(2 + d, K):
            x = th[0] * v[k - 1, a] + (th[1] * v[k - 2, a] if o == 2 else 0.0)
            x += th[o] * u[k - 1 - d, a] + (th[o + 1] * u[k - 2 - d, a] if o == 2 else 0.0)
            v[k, a] = x + w[k, a]
    return v


def _run(est, v, u):
    for k in range(1, len(v)):
        est.update(v[k], u[k - 1])


STRUCTS = [AxisStructure("vn", 1, 0), AxisStructure("ve", 2, 3), AxisStructure("vd", 1, 2)]
TRUTH = [np.array([0.97, 0.03 * 1.1]),  # tau 0.33 s, gain 1.1
         np.array([1.80, -0.815, 0.004, 0.0035]),  # complex pair, delay 3
         np.array([0.95, 0.05 * 0.9])]


def test_the_estimate_reaches_the_truth_within_its_own_confidence():
    rng = np.random.default_rng(1)
    K = 3000
    u = np.repeat(rng.normal(scale=0.6, size=(K // 25, 3)), 25, axis=0)  # steps every 0.25 s
    v = _simulate(TRUTH, STRUCTS, u, 0.002, rng)
    # a start one prior standard deviation off the truth on every coefficient (a prior consistent with it)
    sd0 = 0.05
    start = [t + sd0 * np.where(np.arange(len(t)) % 2, -1.0, 1.0) for t in TRUTH]
    cov0 = [np.eye(len(t)) * sd0 ** 2 for t in start]
    est = RecursiveEstimator(STRUCTS, start, cov0, dt=DT, settings=OnlineSettings(forgetting=0.999))
    _run(est, v, u)
    for st, th, C, truth in zip(STRUCTS, est.thetas, est.covariances, TRUTH, strict=True):
        z = np.abs(th - truth) / np.sqrt(np.diag(C))
        print(f"{st.axis}: estimate {np.round(th, 5)} truth {truth} |z| {np.round(z, 2)}")
        assert np.all(z < 5.0)
        assert static_gain(th, st.order) == pytest.approx(static_gain(truth, st.order), rel=0.05)
    assert np.all(est.updates > 0.9 * K)


def test_a_setpoint_without_information_moves_nothing():
    """Hover: a constant setpoint. The excitation guard keeps every estimate and its covariance exactly as
    they were (no drift, no covariance wind-up), whatever the noise on the velocity."""
    rng = np.random.default_rng(2)
    d = OnlineDesigner(px4())
    est = d.estimator()
    th0, C0 = est.thetas, est.covariances
    u = np.full((2000, 4), 0.02)
    v = 0.02 + 0.01 * rng.normal(size=(2000, 4))
    _run(est, v, u)
    assert not est.excited.any() and np.all(est.updates == 0)
    for a, b in zip(th0, est.thetas, strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(C0, est.covariances, strict=True):
        np.testing.assert_array_equal(a, b)


def test_an_axis_learns_only_while_its_own_setpoint_is_excited():
    rng = np.random.default_rng(3)
    structs = [AxisStructure("vn", 1, 0), AxisStructure("vd", 1, 0)]
    truth = [np.array([0.97, 0.03]), np.array([0.95, 0.05])]
    u = np.column_stack([np.repeat(rng.normal(scale=0.5, size=80), 25), np.zeros(2000)])
    v = _simulate(truth, structs, u, 0.002, rng)
    est = RecursiveEstimator(structs, truth, [np.eye(2) * 1e-4] * 2, dt=DT)
    _run(est, v, u)
    assert est.updates[0] > 1500 and est.updates[1] == 0


@pytest.mark.parametrize("seed", range(4))
def test_coefficients_read_back_what_realize_wrote(seed):
    rng = np.random.default_rng(seed)
    axes = ["vn", "ve", "vd", "yaw_rate"][: 1 + seed % 4]
    structs = [AxisStructure(a, int(rng.integers(1, 3)), int(rng.integers(0, 4))) for a in axes]
    thetas = [rng.uniform(0.1, 0.9, size=s.n_coefficients) for s in structs]
    model, layout, _ = realize(structs, np.concatenate(thetas), np.concatenate(thetas)[None], dt=DT)
    assert axis_structures(layout) == structs
    got = coefficients_of(model.F0, model.G0, structs, layout)
    for a, b in zip(got, thetas, strict=True):
        np.testing.assert_array_equal(a, b)
    other = [t + 0.01 for t in thetas]
    F, G = with_coefficients(model.F0, model.G0, structs, layout, other)
    model2, _, _ = realize(structs, np.concatenate(other), np.concatenate(other)[None], dt=DT)
    np.testing.assert_array_equal(F, model2.F0)
    np.testing.assert_array_equal(G, model2.G0)


def test_the_designer_starts_from_the_model_and_its_vertices():
    veh = px4()
    d = OnlineDesigner(veh)
    assert [s.order for s in d.structures] == [1] * 4 and [s.delay_steps for s in d.structures] == [0] * 4
    np.testing.assert_allclose(d.theta0[0], [1 - DT / 0.3, DT / 0.3])
    # the prior's 95 % region spans the model's vertices: each vertex within about 2.5 sd of the nominal
    for j, (th0, C) in enumerate(zip(d.theta0, d.covariance0, strict=True)):
        for Fi, Gi in zip(veh.model.F, veh.model.G, strict=True):
            dev = coefficients_of(veh.model.F0 + Fi, veh.model.G0 + Gi, d.structures, veh.layout)[j] - th0
            assert float(dev @ np.linalg.solve(C, dev)) < 2.5 ** 2 * 2


def test_every_gain_of_an_accepted_proposal_keeps_the_margins_when_checked_independently():
    """The blend flies only its checked steps; each keeps, on the proposal's polytope, the floor and a tuned
    gain's margins (0.15 s of extra delay at 100 Hz) or at least the applied gain's there (checked here with
    the pre-flight density of samples)."""
    veh = px4()
    d = OnlineDesigner(veh)
    assert d.target == tuning_requirements(0.01) and d.requirements == DEFAULT_REQUIREMENTS
    est = d.estimator()
    K0 = design(veh.model, veh.weights, form=veh.form, mu=veh.mu, method="doubling").K
    p = d.propose(est.thetas, est.covariances, K0)
    assert p.accepted, p.reason
    assert len(p.stages) == len(d.settings.blend_checks) + 1 and np.array_equal(p.stages[-1], p.K)
    now = stability_margins(p.model, K0, points=201, max_delay_steps=15)
    need = min(15, now.delay_margin_steps)
    print(f"applied gain: delay margin {now.delay_margin_steps} on the proposal's polytope; required {need}")
    for K in p.stages:
        m = stability_margins(p.model, K, points=201, max_delay_steps=15)
        assert not m.failures(DEFAULT_REQUIREMENTS), m.describe()
        assert m.delay_margin_steps >= need and m.gain_margin >= 2.0
    b = GainBlend(K0, 0.5)
    b.start(0.0, p.stages)
    flown = {tuple(b.at(t).ravel()) for t in np.arange(0.0, 0.6, 0.01)}
    assert flown == {tuple(K.ravel()) for K in p.stages}
    assert p.model.V >= 2  # one estimate still gives the polytope of its confidence region
    # the designed gain is the library's design on that polytope with the vehicle's knobs
    ref = design(p.model, veh.weights, form=veh.form, mu=veh.mu, method="doubling").K
    np.testing.assert_allclose(p.K_designed, ref, rtol=1e-10, atol=1e-12)


def test_a_switch_that_would_fly_a_less_robust_gain_than_the_applied_one_is_refused():
    """From 0.8 K0, which keeps 15 periods of extra delay on the polytope, the blend toward the design there
    passes a gain with fewer: refused, the applied gain stays."""
    veh = px4()
    d = OnlineDesigner(veh)
    est = d.estimator()
    K_applied = 0.8 * design(veh.model, veh.weights, form=veh.form, mu=veh.mu, method="doubling").K
    model, _ = d.polytope(est.thetas, est.covariances)
    assert stability_margins(model, K_applied, points=41, max_delay_steps=15).delay_margin_steps >= 15
    p = d.propose(est.thetas, est.covariances, K_applied)
    assert not p.accepted and "delay margin" in p.reason and p.K is None


def test_a_large_change_is_taken_a_bounded_step_at_a_time():
    veh = px4()
    s = OnlineSettings(max_change=0.2)
    d = OnlineDesigner(veh, settings=s)
    est = d.estimator()
    K0 = design(veh.model, veh.weights, form=veh.form, mu=veh.mu, method="doubling").K
    K_old = 0.5 * K0
    p = d.propose(est.thetas, est.covariances, K_old)
    assert p.accepted, p.reason
    assert np.linalg.norm(p.K - K_old) <= 0.2 * np.linalg.norm(K_old) * (1 + 1e-12)
    assert 0 < p.step < 1
    np.testing.assert_allclose(p.K, K_old + p.step * (p.K_designed - K_old))


def test_an_implausible_estimate_or_a_failing_margin_is_refused():
    veh = px4()
    d = OnlineDesigner(veh)
    est = d.estimator()
    K0 = design(veh.model, veh.weights, form=veh.form, mu=veh.mu, method="doubling").K
    bad = [t.copy() for t in est.thetas]
    bad[0] = np.array([1.02, 0.03])  # unstable: no velocity loop
    p = d.propose(bad, est.covariances, K0)
    assert not p.accepted and p.K is None and p.reason.startswith("no polytope")
    req = MarginRequirements(2.0, 40, DEFAULT_REQUIREMENTS.sensitivity_peak)
    strict = OnlineDesigner(veh, requirements=req, target=req)
    p = strict.propose(est.thetas, est.covariances, K0)
    assert not p.accepted and "may not fly" in p.reason and "delay margin" in p.reason


def test_the_blend_steps_through_its_stages_and_ends_at_the_target():
    b = GainBlend(np.ones((1, 2)), 0.5)
    np.testing.assert_array_equal(b.at(0.0), np.ones((1, 2)))
    stages = [np.full((1, 2), v) for v in (1.5, 2.0, 2.5, 3.0)]
    b.start(1.0, stages)
    np.testing.assert_array_equal(b.at(1.0), stages[0])
    np.testing.assert_array_equal(b.at(1.26), stages[2])
    np.testing.assert_array_equal(b.at(1.5), stages[-1])
    np.testing.assert_array_equal(b.at(9.0), b.target)
    assert b.fraction(1.1) == pytest.approx(0.2) and b.switches == 1
    with pytest.raises(ValueError):
        b.start(2.0, [])


def test_a_model_with_normalized_commands_is_refused():
    with pytest.raises(ValueError, match="setpoints in m/s"):
        OnlineDesigner(quadrotor())


def test_the_reported_covariance_is_the_spread_of_the_estimates():
    """Over independent noise seeds, the estimates' spread about the truth matches the covariance the
    estimator reports (exponentially weighted least squares over a finite number of samples)."""
    structs = [AxisStructure("vn", 1, 0)]
    truth = [np.array([0.97, 0.03])]
    z = []
    for seed in range(40):
        rng = np.random.default_rng(100 + seed)
        u = np.repeat(rng.normal(scale=0.5, size=(40, 1)), 25, axis=0)
        v = _simulate(truth, structs, u, 0.01, rng)
        est = RecursiveEstimator(structs, truth, [np.eye(2) * 0.05 ** 2], dt=DT,
                                 settings=OnlineSettings(forgetting=0.997, noise_sd=0.01))
        _run(est, v, u)
        dev = est.thetas[0] - truth[0]
        z.append(float(dev @ np.linalg.solve(est.covariances[0], dev)))
    # the squared Mahalanobis distance has mean 2 (two coefficients) when the covariance is right
    print(f"mean squared Mahalanobis distance {np.mean(z):.2f} (2 expected)")
    assert 1.3 < np.mean(z) < 2.9


def test_a_glitch_is_skipped_a_persistent_change_is_learned_and_a_gap_restarts_the_histories():
    structs = [AxisStructure("vn", 1, 0)]
    rng = np.random.default_rng(5)
    u = np.repeat(rng.normal(scale=0.5, size=(120, 1)), 25, axis=0)
    est = RecursiveEstimator(structs, [np.array([0.97, 0.03])], [np.eye(2) * 1e-6], dt=DT,
                             settings=OnlineSettings(noise_sd=0.001))
    v = _simulate([np.array([0.97, 0.03])], structs, u[:1500], 0.001, rng)
    v[1000, 0] += 0.5  # one glitch in the telemetry
    _run(est, v, u[:1500])
    assert est.skipped[0] >= 1
    assert static_gain(est.thetas[0], 1) == pytest.approx(1.0, rel=0.02)
    v2 = _simulate([np.array([0.97, 0.06])], structs, u[1500:], 0.001, rng)  # the gain has doubled
    _run(est, v2, u[1500:])
    assert static_gain(est.thetas[0], 1) == pytest.approx(2.0, rel=0.1)
    n = est.updates[0]
    est.update(np.array([np.nan]), np.array([0.1]))
    assert est.gaps == 1 and not est.excited.any()
    est.update(np.array([0.1]), np.array([0.1]))
    assert est.updates[0] == n  # the histories and the excitation window fill again first


@pytest.mark.parametrize("bad", [{"forgetting": 0.0}, {"forgetting": 1.5}, {"confidence": 1.0},
                                 {"blend_s": -1.0}, {"blend_checks": (1.0,)}, {"max_vertices": 1}])
def test_bad_settings_are_refused(bad):
    with pytest.raises(ValueError):
        OnlineSettings(**bad)
