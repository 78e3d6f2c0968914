"""The regulator: paper numbers, and properties checked against independent computations."""

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st

from rrlqr import (
    ConvergenceError,
    PolytopicModel,
    TimeVaryingModel,
    Weights,
    block_step,
    closed_step,
    design,
    examples,
    finite_horizon,
    nominal_lqr,
    riccati_map,
)


def lqr(F, G, Q, R):
    """Nominal LQR with u = K x, from scipy's DARE."""
    P = sla.solve_discrete_are(F, G, Q, R)
    return -np.linalg.solve(R + G.T @ P @ G, G.T @ P @ F), P


def literal_theorem1(model, Q, R, P, mu_bar):
    """Eqs. (17)-(19) exactly as printed (the nV x nV inverse); fine for moderate mu_bar only."""
    V, n = model.V, model.n
    Fv = V * model.F.reshape(V * n, n)
    Gv = V * model.G.reshape(V * n, model.m)
    Ri = np.linalg.inv(R)
    S = np.linalg.inv(np.eye(V * n) / mu_bar + Gv @ Ri @ Gv.T)
    Fb = model.F0 - model.G0 @ Ri @ Gv.T @ S @ Fv
    Rb = Ri @ (np.eye(model.m) - Gv.T @ S @ Gv @ Ri)
    Qb = Q + Fv.T @ S @ Fv
    G0 = model.G0
    K = (-Rb @ G0.T @ np.linalg.inv(np.eye(n) + P @ G0 @ Rb @ G0.T) @ P @ Fb - Ri @ Gv.T @ S @ Fv)
    Gb = G0 @ sla.sqrtm(Rb).real
    Pk = Qb + Fb.T @ P @ Fb - Fb.T @ P @ Gb @ np.linalg.inv(np.eye(model.m) + Gb.T @ P @ Gb) @ Gb.T @ P @ Fb
    L = Fb - G0 @ np.linalg.inv(np.linalg.inv(Rb) + G0.T @ P @ G0) @ G0.T @ P @ Fb
    return L, K, Pk


@st.composite
def systems(draw):
    """Random polytopic systems with n in 2..4, m in 1..2, V in 1..3 and an SPD P_{k+1}."""
    n = draw(st.integers(2, 4))
    m = draw(st.integers(1, 2))
    V = draw(st.integers(1, 3))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    F0 = rng.normal(size=(n, n))
    G0 = rng.normal(size=(n, m))
    F = 0.3 * rng.normal(size=(V, n, n))
    G = 0.3 * rng.normal(size=(V, n, m))
    A = rng.normal(size=(n, n))
    P = A @ A.T + n * np.eye(n)
    return PolytopicModel(F0, G0, F, G), P


def test_example2_gain_matches_the_paper():
    ex = examples.quadrotor()
    r = design(ex.model, ex.weights, form="closed", mu=1e10, method="iterate")
    assert np.abs(r.K - examples.K_PAPER_QUADROTOR).max() < 1.0
    assert r.residual < 1e-10


@pytest.mark.parametrize("example", ["paper1", "quadrotor"])
@pytest.mark.parametrize("form", ["block", "closed"])
def test_iteration_and_dare_agree(example, form):
    ex = examples.get(example)
    mu = 1e10 if example == "quadrotor" else 1e5
    it = design(ex.model, ex.weights, form=form, mu=mu, beta=1.2, method="iterate")
    dr = design(ex.model, ex.weights, form=form, mu=mu, beta=1.2, method="dare")
    db = design(ex.model, ex.weights, form=form, mu=mu, beta=1.2, method="doubling")
    for other in (it, db):
        np.testing.assert_allclose(other.K, dr.K, rtol=1e-6, atol=1e-8 * np.abs(dr.K).max())
        np.testing.assert_allclose(other.P, dr.P, rtol=1e-6, atol=1e-8 * np.abs(dr.P).max())
        assert other.residual < 1e-10
    assert dr.residual < 1e-10


@pytest.mark.parametrize("mu", [1e-2, 1.0, 1e6, 1e15])
def test_zero_vertices_give_nominal_lqr(mu):
    ex = examples.quadrotor()
    nominal = ex.model.nominal()
    K_ref, P_ref = lqr(nominal.F0, nominal.G0, ex.weights.Q, ex.weights.R)
    for method in ("dare", "iterate"):
        r = design(nominal, ex.weights, form="closed", mu=mu, method=method)
        np.testing.assert_allclose(r.K, K_ref, rtol=1e-6, atol=1e-9 * np.abs(K_ref).max())
        np.testing.assert_allclose(r.P, P_ref, rtol=1e-6, atol=1e-9 * np.abs(P_ref).max())


def test_block_form_with_zero_vertices_tends_to_lqr_as_mu_grows():
    ex = examples.paper1()
    nominal = ex.model.nominal()
    K_ref, _ = lqr(nominal.F0, nominal.G0, ex.weights.Q, ex.weights.R)
    errs = [np.abs(design(nominal, ex.weights, form="block", mu=mu, beta=1.2, method="dare").K - K_ref).max()
            for mu in (1e2, 1e4, 1e6)]
    assert errs[0] > errs[1] > errs[2] and errs[2] < 1e-4


@settings(max_examples=40, deadline=None)
@given(systems())
def test_block_form_tends_to_closed_form_as_beta_tends_to_one(sys_and_P):
    model, P = sys_and_P
    Q, R = np.eye(model.n), np.eye(model.m)
    mu = 10.0
    _, Kc, _ = closed_step(model, Q, R, P, mu_bar=mu)
    diffs = []
    for eps in (1e-3, 1e-5):
        _, Kb, _ = block_step(model, Q, R, P, mu=mu, beta=1.0 + eps)
        diffs.append(np.abs(Kb - Kc).max() / max(1.0, np.abs(Kc).max()))
    assert diffs[1] < 1e-3
    assert diffs[1] <= diffs[0] * 0.1 + 1e-9  # O(beta - 1)


@settings(max_examples=40, deadline=None)
@given(systems())
def test_closed_step_equals_the_printed_formulas(sys_and_P):
    model, P = sys_and_P
    Q, R = np.eye(model.n), np.eye(model.m)
    for mu in (0.5, 100.0):
        L, K, Pk = closed_step(model, Q, R, P, mu_bar=mu)
        L0, K0, P0 = literal_theorem1(model, Q, R, P, mu)
        scale = max(1.0, np.abs(K0).max())
        np.testing.assert_allclose(K, K0, atol=1e-7 * scale)
        np.testing.assert_allclose(L, L0, atol=1e-7 * max(1.0, np.abs(L0).max()))
        np.testing.assert_allclose(Pk, P0, rtol=1e-7, atol=1e-7 * np.abs(P0).max())
        np.testing.assert_allclose(L, model.F0 + model.G0 @ K, atol=1e-9 * max(1.0, np.abs(L).max()))


def test_literal_formula_collapses_where_ours_does_not():
    """The reason for the square-root form (README, Numerics): same gain at mu_bar 1e12 and 1.2e15."""
    ex = examples.paper1()
    K12 = design(ex.model, ex.weights, form="closed", mu=1e12).K
    K15 = design(ex.model, ex.weights, form="closed", mu=1.2e15).K
    np.testing.assert_allclose(K15, K12, rtol=1e-6)
    for mu in (1e12, 1.2e15, 1e16):
        for method in ("dare", "doubling", "iterate"):
            r = design(ex.model, ex.weights, form="closed", mu=mu, method=method)
            np.testing.assert_allclose(r.K, K12, rtol=1e-6)
            assert r.residual < 1e-10


def test_riccati_residual_of_the_fixed_point_is_small():
    ex = examples.quadrotor()
    r = design(ex.model, ex.weights, form="closed", mu=1e10, method="dare")
    _, K1, P1 = closed_step(ex.model, ex.weights.Q, ex.weights.R, r.P, mu_bar=1e10)
    assert np.linalg.norm(P1 - r.P) / np.linalg.norm(r.P) < 1e-10
    np.testing.assert_allclose(K1, r.K, rtol=1e-8, atol=1e-8)
    # Theorem 2: the nominal closed loop L is Schur.
    assert np.abs(np.linalg.eigvals(r.L)).max() < 1.0


def test_finite_horizon_runs_backwards_and_converges_to_the_infinite_gain():
    ex = examples.paper1()
    hr = finite_horizon(ex.model, ex.weights, horizon=60, form="closed", mu=1e5)
    assert hr.K.shape == (60, 1, 4) and hr.P.shape == (61, 4, 4)
    np.testing.assert_array_equal(hr.P[60], ex.weights.P0)
    _, K, _ = closed_step(ex.model, ex.weights.Q, ex.weights.R, hr.P[1], mu_bar=1e5)
    np.testing.assert_allclose(hr.K[0], K)
    inf = design(ex.model, ex.weights, form="closed", mu=1e5)
    np.testing.assert_allclose(hr.K[0], inf.K, rtol=1e-6)


def test_finite_horizon_with_time_varying_models():
    ex = examples.paper1()
    models = tuple(ex.model.scaled(r) for r in np.linspace(0.5, 1.5, 5))
    hr = finite_horizon(TimeVaryingModel(models), ex.weights, form="block", mu=10.0, beta=1.2)
    P = np.asarray(ex.weights.P0)
    for k in range(4, -1, -1):
        _, K, P = block_step(models[k], ex.weights.Q, ex.weights.R, P, mu=10.0, beta=1.2)
        np.testing.assert_allclose(hr.K[k], K)
    with pytest.raises(ValueError, match="does not match"):
        finite_horizon(TimeVaryingModel(models), ex.weights, horizon=3, form="closed", mu=1.0)


def test_non_convergence_is_its_own_error():
    ex = examples.quadrotor()
    with pytest.raises(ConvergenceError) as info:
        design(ex.model, ex.weights, form="closed", mu=1e10, max_iter=5)
    assert info.value.iterations == 5 and info.value.residual > 0


def test_unstabilizable_system_fails_cleanly():
    model = PolytopicModel(2.0 * np.eye(2), np.zeros((2, 1)), [np.zeros((2, 2))], [np.zeros((2, 1))])
    w = Weights.identity(2, 1)
    for method in ("dare", "doubling"):
        with pytest.raises(ConvergenceError):
            design(model, w, form="closed", mu=1.0, method=method)
    with pytest.raises(ConvergenceError):
        design(model, w, form="closed", mu=1.0, max_iter=2000)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        (dict(form="closed", mu=0.0), "mu must be a finite number > 0"),
        (dict(form="closed", mu=float("nan")), "mu must be"),
        (dict(form="block", mu=1.0, beta=1.0), "beta must be a finite number > 1"),
        (dict(form="block", mu=1.0), "beta is required"),
        (dict(form="nope", mu=1.0), "form must be one of"),
        (dict(form="closed", mu=1.0, method="newton"), "method must be one of"),
    ],
)
def test_bad_settings_are_rejected(kw, message):
    ex = examples.paper1()
    with pytest.raises(ValueError, match=message):
        design(ex.model, ex.weights, **kw)


def test_weights_must_match_the_model():
    ex = examples.paper1()
    with pytest.raises(ValueError, match=r"Q must have shape \(4, 4\)"):
        design(ex.model, Weights.identity(3, 1), form="closed", mu=1.0)


def literal_lemma3(model, Q, R, P, mu, beta):
    """One step of Lemma 3 exactly as printed: the 7x7 block system (15), one LU solve (moderate mu only)."""
    n, m, V = model.n, model.m, model.V
    nV = n * V
    sizes = [n, m, n, nV, nV, n, m]
    off = np.concatenate([[0], np.cumsum(sizes)])
    N = int(off[-1])
    Fv = V * model.F.reshape(nV, n)
    Gv = V * model.G.reshape(nV, m)
    M = np.zeros((N, N))

    def put(i, j, block):
        M[off[i]:off[i + 1], off[j]:off[j + 1]] = block
        if i != j:
            M[off[j]:off[j + 1], off[i]:off[i + 1]] = block.T

    put(0, 0, np.linalg.inv(P))
    put(0, 5, np.eye(n))
    put(1, 1, np.linalg.inv(R))
    put(1, 6, np.eye(m))
    put(2, 2, np.linalg.inv(Q))
    put(3, 3, (1.0 - 1.0 / beta) / mu * np.eye(nV))
    put(3, 5, np.tile(np.eye(n), (V, 1)))
    put(3, 6, -np.tile(model.G0, (V, 1)))
    put(4, 4, 1.0 / (beta * mu) * np.eye(nV))
    put(4, 6, -Gv)
    rhs = np.zeros((N, n))
    rhs[off[2]:off[3]] = -np.eye(n)
    rhs[off[3]:off[4]] = np.tile(model.F0, (V, 1))
    rhs[off[4]:off[5]] = Fv
    X = np.linalg.solve(M, rhs)
    Pk = rhs.T @ X
    return X[off[5]:off[6]], X[off[6]:off[7]], 0.5 * (Pk + Pk.T)


@settings(max_examples=30, deadline=None)
@given(systems(), st.sampled_from([0.5, 1.0, 100.0]), st.sampled_from([1.05, 1.2, 3.0]))
def test_block_step_equals_the_literal_block_system(sys_and_P, mu, beta):
    """The scaled form of the block step is eq. (15) itself, where the literal solve is still accurate."""
    model, P = sys_and_P
    Q, R = np.eye(model.n), np.eye(model.m)
    L, K, Pk = block_step(model, Q, R, P, mu=mu, beta=beta)
    L0, K0, P0 = literal_lemma3(model, Q, R, P, mu, beta)
    np.testing.assert_allclose(K, K0, atol=1e-7 * max(1.0, np.abs(K0).max()))
    np.testing.assert_allclose(L, L0, atol=1e-7 * max(1.0, np.abs(L0).max()))
    np.testing.assert_allclose(Pk, P0, atol=1e-7 * np.abs(P0).max())


@settings(max_examples=25, deadline=None)
@given(rho=st.floats(0.5, 2.0), mu=st.sampled_from([1.0, 1e5, 1e10, 1.2e15]),
       form=st.sampled_from(["block", "closed"]))
def test_three_solvers_agree_over_the_margin_search_range(rho, mu, form):
    """Example 1 at every rho the margin search visits: iterate, dare and doubling give one gain, or all fail.

    The fixed point is checked by its own property (one more step of the form's map leaves P unchanged) and
    the three methods against each other; Example 1 is stabilizable at every rho, so none may fail.
    """
    ex = examples.paper1()
    model = ex.model.scaled(rho)
    results = [design(model, ex.weights, form=form, mu=mu, beta=1.2, method=method)
               for method in ("iterate", "dare", "doubling")]
    ref = results[1]
    assert np.all(np.abs(np.linalg.eigvals(ref.L)) < 1.0)  # Theorem 2: the design's own loop is Schur
    for r in results:
        assert r.residual < 1e-9
        np.testing.assert_allclose(r.K, ref.K, rtol=1e-6, atol=1e-8 * np.abs(ref.K).max())
        np.testing.assert_allclose(r.P, ref.P, rtol=1e-6, atol=1e-8 * np.abs(ref.P).max())


@pytest.mark.parametrize("rho", [1.3, 1.5, 1.9])
def test_block_form_at_the_papers_penalty_does_not_diverge(rho):
    """The paper's own Example 1 (mu = 1.2e15) at rho the literal block solve diverged on."""
    ex = examples.paper1()
    model = ex.model.scaled(rho)
    it = design(model, ex.weights, form="block", mu=1.2e15, beta=1.2, method="iterate")
    db = design(model, ex.weights, form="block", mu=1.2e15, beta=1.2, method="doubling")
    np.testing.assert_allclose(it.K, db.K, rtol=1e-7)
    # same gain as at mu = 1e10 (the penalty is in the flat region of Table 1 there)
    K10 = design(model, ex.weights, form="block", mu=1e10, beta=1.2, method="dare").K
    np.testing.assert_allclose(it.K, K10, rtol=1e-4)


@pytest.mark.parametrize("mu", [1e-2, 1.0, 1e5, 1e10, 1.2e15, 1e16])
def test_block_form_is_consistent_from_small_to_huge_mu(mu):
    """Across the whole mu range, a converged block design is a fixed point and the three methods agree."""
    ex = examples.paper1()
    rs = [design(ex.model, ex.weights, form="block", mu=mu, beta=1.2, method=m)
          for m in ("iterate", "dare", "doubling")]
    for r in rs:
        assert r.residual < 1e-9
        np.testing.assert_allclose(r.K, rs[1].K, rtol=1e-6, atol=1e-9)


# --- stopping rules and validation, each against its own definition -------------------------------------
@pytest.mark.parametrize("form", ["closed", "block"])
@pytest.mark.parametrize("tol", [1e-4, 1e-8, 1e-12])
def test_iteration_stops_at_the_first_step_within_tol(form, tol):
    """``iterations`` is the first k with ||P_k - P_{k-1}|| <= tol ||P_k||, recomputed with the public map."""
    ex = examples.paper1()
    r = design(ex.model, ex.weights, form=form, mu=1e5, beta=1.2, method="iterate", tol=tol)
    step = riccati_map(ex.model, ex.weights, form=form, mu=1e5, beta=1.2)
    P, changes = np.asarray(ex.weights.P0), []
    for _ in range(r.iterations):
        _, _, Pn = step(P)
        changes.append(np.linalg.norm(Pn - P) / np.linalg.norm(Pn))
        P = Pn
    assert changes[-1] <= tol * (1 + 1e-6)
    assert all(c > tol * (1 - 1e-6) for c in changes[:-1])
    np.testing.assert_allclose(r.P, P, rtol=1e-9)


def test_a_looser_tol_stops_sooner_and_a_tighter_one_is_more_accurate():
    ex = examples.quadrotor()
    ref = design(ex.model, ex.weights, form="closed", mu=1e10, method="doubling")
    loose = design(ex.model, ex.weights, form="closed", mu=1e10, tol=1e-6)
    tight = design(ex.model, ex.weights, form="closed", mu=1e10, tol=1e-12)
    assert loose.iterations < tight.iterations
    err = [np.linalg.norm(r.P - ref.P) / np.linalg.norm(ref.P) for r in (loose, tight)]
    assert err[1] < err[0] and err[1] < 1e-9


@pytest.mark.parametrize(("kw", "message"), [
    (dict(tol=0.0), "tol must be"), (dict(tol=-1e-3), "tol must be"), (dict(tol=float("nan")), "tol must be"),
    (dict(max_iter=0), "max_iter must be"), (dict(max_iter=2.5), "max_iter must be"),
    (dict(max_iter=True), "max_iter must be"),
])
def test_bad_stopping_rules_are_refused(kw, message):
    ex = examples.paper1()
    with pytest.raises(ValueError, match=message):
        design(ex.model, ex.weights, form="closed", mu=1.0, **kw)


def test_max_iter_is_the_exact_limit():
    ex = examples.quadrotor()
    converged = design(ex.model, ex.weights, form="closed", mu=1e10)
    again = design(ex.model, ex.weights, form="closed", mu=1e10, max_iter=converged.iterations)
    assert again.iterations == converged.iterations
    with pytest.raises(ConvergenceError) as info:
        design(ex.model, ex.weights, form="closed", mu=1e10, max_iter=converged.iterations - 1)
    assert info.value.iterations == converged.iterations - 1 and info.value.residual > 1e-12


def test_results_record_their_settings():
    ex = examples.paper1()
    c = design(ex.model, ex.weights, form="closed", mu=10.0, method="dare")
    assert (c.form, c.method, c.mu, c.iterations) == ("closed", "dare", 10.0, 0) and np.isnan(c.beta)
    b = design(ex.model, ex.weights, form="block", mu=10.0, beta=1.5, method="doubling")
    assert (b.form, b.method, b.mu, b.beta) == ("block", "doubling", 10.0, 1.5)
    assert b.K.shape == (1, 4) and b.L.shape == (4, 4) and b.P.shape == (4, 4)
    np.testing.assert_allclose(b.P, b.P.T)
    assert np.all(np.linalg.eigvalsh(b.P) > 0)


def test_the_block_forms_L_is_its_own_predicted_closed_loop():
    """Lemma 3's L is not F0 + G0 K (the fictitious input acts too): the literal solve says the same."""
    ex = examples.paper1()
    P = 2.0 * np.eye(4)
    L, K, _ = block_step(ex.model, ex.weights.Q, ex.weights.R, P, mu=10.0, beta=1.2)
    L0, _, _ = literal_lemma3(ex.model, np.asarray(ex.weights.Q), np.asarray(ex.weights.R), P, 10.0, 1.2)
    np.testing.assert_allclose(L, L0, atol=1e-10)
    assert np.abs(L - (ex.model.F0 + ex.model.G0 @ K)).max() > 1e-3


def test_finite_horizon_checks_its_arguments():
    ex = examples.paper1()
    with pytest.raises(ValueError, match="horizon is required"):
        finite_horizon(ex.model, ex.weights, form="closed", mu=1.0)
    with pytest.raises(ValueError, match="horizon must be >= 1"):
        finite_horizon(ex.model, ex.weights, horizon=0, form="closed", mu=1.0)
    with pytest.raises(ValueError, match="must be a PolytopicModel or a TimeVaryingModel"):
        finite_horizon("model", ex.weights, horizon=2, form="closed", mu=1.0)
    with pytest.raises(ValueError, match="beta is required"):
        finite_horizon(ex.model, ex.weights, horizon=2, form="block", mu=1.0)
    hr = finite_horizon(ex.model, ex.weights, horizon=1, form="block", mu=1.0, beta=2.0)
    assert hr.K.shape == (1, 1, 4) and (hr.form, hr.mu, hr.beta) == ("block", 1.0, 2.0)
    _, K, P = block_step(ex.model, ex.weights.Q, ex.weights.R, ex.weights.P0, mu=1.0, beta=2.0)
    np.testing.assert_allclose(hr.K[0], K)
    np.testing.assert_allclose(hr.P[0], P)


def test_step_functions_check_their_penalties():
    ex = examples.paper1()
    Q, R, P = ex.weights.Q, ex.weights.R, ex.weights.P0
    with pytest.raises(ValueError, match="mu_bar must be"):
        closed_step(ex.model, Q, R, P, mu_bar=0.0)
    with pytest.raises(ValueError, match="beta must be a finite number > 1"):
        block_step(ex.model, Q, R, P, mu=1.0, beta=0.5)
    with pytest.raises(ValueError, match="form must be one of"):
        riccati_map(ex.model, ex.weights, form="open", mu=1.0)
    with pytest.raises(ValueError, match=r"R must have shape \(1, 1\)"):
        riccati_map(ex.model, Weights(np.eye(4), np.eye(2), np.eye(4)), form="closed", mu=1.0)


def test_nominal_lqr_is_scipys_lqr():
    ex = examples.quadrotor()
    K_ref, _ = lqr(ex.model.F0, ex.model.G0, np.asarray(ex.weights.Q), np.asarray(ex.weights.R))
    np.testing.assert_allclose(nominal_lqr(ex.model, ex.weights), K_ref, rtol=1e-8)
    bad = PolytopicModel(2.0 * np.eye(2), np.zeros((2, 1)), [np.zeros((2, 2))], [np.zeros((2, 1))])
    with pytest.raises(ConvergenceError):
        nominal_lqr(bad, Weights.identity(2, 1))


@pytest.mark.parametrize("form", ["closed", "block"])
def test_starting_at_the_fixed_point_takes_one_step(form):
    """From P0 = the DARE's P the first step already changes nothing: one iteration, allowed by max_iter=1."""
    ex = examples.paper1()
    fixed = design(ex.model, ex.weights, form=form, mu=1e5, beta=1.2, method="dare")
    at_fixed = Weights(ex.weights.Q, ex.weights.R, fixed.P)
    r = design(ex.model, at_fixed, form=form, mu=1e5, beta=1.2, method="iterate", tol=1e-9, max_iter=1)
    assert r.iterations == 1
    np.testing.assert_allclose(r.K, fixed.K, rtol=1e-8)


def test_failures_of_the_direct_solvers_report_no_iterations():
    bad = PolytopicModel(2.0 * np.eye(2), np.zeros((2, 1)), [np.zeros((2, 2))], [np.zeros((2, 1))])
    w = Weights.identity(2, 1)
    with pytest.raises(ConvergenceError) as info:
        design(bad, w, form="closed", mu=1.0, method="dare")
    assert info.value.iterations == 0 and info.value.residual == float("inf")
    with pytest.raises(ConvergenceError) as info:
        nominal_lqr(bad, w)
    assert info.value.iterations == 0 and info.value.residual == float("inf")
    with pytest.raises(ConvergenceError) as info:
        design(bad, w, form="closed", mu=1.0, method="doubling")
    assert "doubling" in str(info.value)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 8), m=st.integers(1, 3), radius=st.floats(0.5, 1.2),
       authority=st.sampled_from([1e-2, 0.1, 1.0]), seed=st.integers(0, 2**31 - 1))
def test_the_doublings_early_stop_leaves_no_more_than_its_tolerance(n, m, radius, authority, seed):
    """The doubling may stop a step early, on its error bound ``||A_{k+1}||^2``: that step must change P by
    no more than the tolerance, which the plain rule (stop once a change is within tol) shows by taking it.

    Weak control (``authority``) and open loops near the unit circle give slow, nearly marginal closed loops;
    scipy's DARE is the reference.
    """
    from unittest import mock

    from rrlqr import _riccati

    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A *= radius / np.abs(np.linalg.eigvals(A)).max()
    B = authority * rng.normal(size=(n, m))
    C = rng.normal(size=(n, n))
    Q, R = C @ C.T / n + 1e-3 * np.eye(n), np.eye(m)
    d = _riccati._Data(A, B, Q, R, np.zeros((m, n)), 1.0, m)
    try:
        ref = sla.solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError):
        return  # no stabilizing solution to compare with
    early = _riccati._doubling(d)
    with mock.patch.object(_riccati, "ERROR_BOUND_SHARE", 0.0):  # only the rule on the change of H
        plain = _riccati._doubling(d)
    size = np.linalg.norm(plain)
    assert np.linalg.norm(early - plain) <= 1e-12 * size
    assert np.linalg.norm(early - ref) <= 1e-7 * size  # scipy's own accuracy on these, not ours


def test_a_slow_mode_of_small_cost_does_not_stop_the_doubling_early():
    """A fast mode of large cost beside a slow one (0.9999) of tiny cost: the change of P collapses once the
    fast mode has converged, while the slow one is still far from it. A stop extrapolated from the changes
    alone returned P[1, 1] = 3.2e-9 against the DARE's 5.0e-7; the error bound does not stop there."""
    from rrlqr import design_many

    model = PolytopicModel(np.diag([2.0, 0.9999]), [[1.0], [0.0]], [np.diag([0.01, 0.0])], [[[0.0], [0.0]]])
    w = Weights(np.diag([1.0, 1e-10]), np.eye(1), np.eye(2))
    ref = design(model, w, form="closed", mu=10.0, method="dare")
    one = design(model, w, form="closed", mu=10.0, method="doubling")
    many = design_many(model, w, mu=[10.0], form="closed")
    for P in (one.P, many.P[0]):
        np.testing.assert_allclose(P, ref.P, rtol=1e-6, atol=1e-6 * abs(ref.P[1, 1]))
