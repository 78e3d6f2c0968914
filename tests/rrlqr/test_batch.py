"""Many designs at once: each member is the one-at-a-time design, and a failed member is reported."""

import numpy as np
import pytest
import scipy.linalg as sla

from rrlqr import (
    BatchConvergenceError,
    BatchResult,
    ConvergenceError,
    PolytopicModel,
    Weights,
    design,
    design_many,
    examples,
)

RTOL = 1e-10  # the brief of design_many: each gain equals design()'s to 1e-10 relative


def rel(a, b):
    """Relative difference in the Frobenius norm."""
    return np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b)


def assert_member_is_design(result, i, ref):
    assert result.ok[i], result.errors[i]
    assert result.errors[i] == ""
    for name in ("K", "P", "L"):
        assert rel(getattr(result, name)[i], getattr(ref, name)) <= RTOL, name
    assert result.iterations[i] == ref.iterations
    assert result.residual[i] == pytest.approx(ref.residual, rel=1e-3, abs=1e-14)
    one = result[i]
    assert (one.form, one.method, one.mu) == (ref.form, ref.method, ref.mu)
    assert one.beta == ref.beta or (np.isnan(one.beta) and np.isnan(ref.beta))


def random_model(n=8, m=4, V=4, seed=0):
    """A stabilizable random model: F0 with spectral radius 1.05, vertex perturbations of size 0.05."""
    rng = np.random.default_rng(seed)
    F0 = rng.normal(size=(n, n))
    F0 *= 1.05 / np.abs(np.linalg.eigvals(F0)).max()
    return PolytopicModel(F0, rng.normal(size=(n, m)), 0.05 * rng.normal(size=(V, n, n)),
                          0.05 * rng.normal(size=(V, n, m)))


def random_weights(count, n=8, m=4, seed=1):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        X, Y = rng.normal(size=(n, n)), rng.normal(size=(m, m))
        out.append(Weights(X @ X.T + 0.1 * np.eye(n), Y @ Y.T + 0.1 * np.eye(m), np.eye(n)))
    return out


# --- each member is design()'s ---------------------------------------------------------------------------
@pytest.mark.parametrize("example", ["paper1", "quadrotor"])
@pytest.mark.parametrize("form", ["closed", "block"])
def test_members_are_the_single_designs_over_the_papers_penalties(example, form):
    """From a small penalty to the paper's (Example 1: 1.2e15; Example 2: 1e10) and beyond, doubling."""
    ex = examples.get(example)
    mus = [1e-2, 1.0, 10.0, 1e5, 1e10, 1.2e15, 1e16]
    r = design_many(ex.model, ex.weights, mu=mus, form=form, beta=1.2)
    assert isinstance(r, BatchResult) and len(r) == len(mus) and r.ok.all()
    for i, mu in enumerate(mus):
        assert_member_is_design(r, i, design(ex.model, ex.weights, form=form, mu=mu, beta=1.2,
                                             method="doubling"))


@pytest.mark.parametrize("form", ["closed", "block"])
def test_the_batched_recursion_is_the_single_recursion(form):
    """``iterate`` from P0 (Example 2's P0 = 1e12 I8): the same iteration count and gain per member."""
    ex = examples.quadrotor()
    mus = [1e-2, 1.0, 1e5, 1e10]
    betas = [1.2, 1.5, 2.0, 3.0]
    r = design_many(ex.model, ex.weights, mu=mus, form=form, beta=betas, method="iterate")
    for i, mu in enumerate(mus):
        ref = design(ex.model, ex.weights, form=form, mu=mu, beta=betas[i], method="iterate")
        assert_member_is_design(r, i, ref)
        assert ref.iterations > 1


@pytest.mark.parametrize("form", ["closed", "block"])
def test_members_with_their_own_weights_and_penalties_on_a_random_model(form):
    """n = 8, m = 4, V = 4: one Weights, mu and beta per member."""
    model = random_model()
    ws = random_weights(12)
    mus = np.geomspace(1e-2, 1e12, 12)
    betas = np.linspace(1.1, 4.0, 12)
    r = design_many(model, ws, mu=mus, form=form, beta=betas)
    assert r.K.shape == (12, 4, 8) and r.P.shape == (12, 8, 8) and r.L.shape == (12, 8, 8)
    for i in range(12):
        assert_member_is_design(r, i, design(model, ws[i], form=form, mu=mus[i], beta=betas[i],
                                             method="doubling"))


def test_members_over_models_are_the_single_designs():
    """The margin search's batch: the vertices (rho F_i, G_i) for several rho, one model per member."""
    ex = examples.paper1()
    rhos = [0.5, 1.0, 1.5, 1.9]
    r = design_many([ex.model.scaled(rho) for rho in rhos], ex.weights, mu=1e5, form="block", beta=1.2)
    for i, rho in enumerate(rhos):
        assert_member_is_design(r, i, design(ex.model.scaled(rho), ex.weights, form="block", mu=1e5, beta=1.2,
                                             method="doubling"))


def test_every_member_is_a_stabilizing_fixed_point():
    """Properties, independent of design(): small residual, Schur L = F0 + G0 K (Theorem 2), and, with the
    vertices removed, scipy's LQR."""
    model = random_model(seed=4)
    ws = random_weights(6, seed=5)
    r = design_many(model, ws, mu=np.geomspace(1.0, 1e9, 6))
    for i in range(6):
        assert r.residual[i] < 1e-10
        np.testing.assert_allclose(r.L[i], model.F0 + model.G0 @ r.K[i], atol=1e-10 * np.abs(r.L[i]).max())
        assert np.abs(np.linalg.eigvals(r.L[i])).max() < 1.0
        _, Kb, Pb = closed_loop_step(model, ws[i], r.P[i], float(r.mu[i]))
        assert rel(Pb, r.P[i]) < 1e-10 and rel(Kb, r.K[i]) < 1e-9
    nominal = model.nominal()
    r0 = design_many(nominal, ws, mu=1e3)
    for i, w in enumerate(ws):
        Q, R = np.asarray(w.Q), np.asarray(w.R)
        P = sla.solve_discrete_are(nominal.F0, nominal.G0, Q, R)
        K = -np.linalg.solve(R + nominal.G0.T @ P @ nominal.G0, nominal.G0.T @ P @ nominal.F0)
        assert rel(r0.K[i], K) < 1e-8 and rel(r0.P[i], P) < 1e-8


def closed_loop_step(model, w, P, mu):
    from rrlqr import closed_step

    return closed_step(model, w.Q, w.R, P, mu_bar=mu)


# --- failed members ---------------------------------------------------------------------------------------
def unstabilizable(like):
    """A model of ``like``'s sizes with an unstable mode no input reaches (F0 = 2 I, G0 = 0)."""
    n, m, V = like.n, like.m, like.V
    return PolytopicModel(2.0 * np.eye(n), np.zeros((n, m)), np.zeros((V, n, n)), np.zeros((V, n, m)))


def test_a_non_stabilizable_member_is_reported_and_the_others_are_returned():
    ex = examples.paper1()
    bad = unstabilizable(ex.model)
    with pytest.raises(ConvergenceError):
        design(bad, ex.weights, form="closed", mu=1e5, method="doubling")
    models = [ex.model, bad, ex.model.scaled(1.5)]
    r = design_many(models, ex.weights, mu=1e5)
    assert r.ok.tolist() == [True, False, True]
    assert r.failed.tolist() == [1]
    assert "doubling" in r.errors[1] and "no stabilizing solution" in r.errors[1]
    assert np.isnan(r.K[1]).all() and np.isnan(r.P[1]).all() and np.isnan(r.L[1]).all()
    assert r.residual[1] == np.inf
    for i in (0, 2):
        assert_member_is_design(r, i, design(models[i], ex.weights, form="closed", mu=1e5, method="doubling"))
    with pytest.raises(ConvergenceError, match=r"^member 1: "):
        r[1]
    first_line = r"^1 of 3 designs failed: member 1 \(mu 100000\)"
    with pytest.raises(BatchConvergenceError, match=first_line) as info:
        r.raise_failures()
    assert info.value.failures == {1: r.errors[1]}
    with pytest.raises(BatchConvergenceError) as again:
        design_many(models, ex.weights, mu=1e5, on_failure="raise")
    assert again.value.failures == info.value.failures
    design_many([ex.model, ex.model], ex.weights, mu=1e5, on_failure="raise").raise_failures()  # none failed


def test_members_stopped_by_the_iteration_limit_are_reported_as_design_reports_them():
    """With ``max_iter`` between the members' iteration counts, exactly the members design() refuses fail."""
    ex = examples.quadrotor()
    mus = [1e-2, 1.0, 1e4, 1e10]
    counts = [design(ex.model, ex.weights, form="closed", mu=mu).iterations for mu in mus]
    limit = sorted(counts)[1]
    assert min(counts) <= limit < max(counts)
    r = design_many(ex.model, ex.weights, mu=mus, method="iterate", max_iter=limit)
    for i, mu in enumerate(mus):
        if counts[i] <= limit:
            assert_member_is_design(r, i, design(ex.model, ex.weights, form="closed", mu=mu, max_iter=limit))
        else:
            with pytest.raises(ConvergenceError):
                design(ex.model, ex.weights, form="closed", mu=mu, max_iter=limit)
            assert not r.ok[i] and f"did not converge in {limit} iterations" in r.errors[i]
            assert r.iterations[i] == limit and np.isnan(r.K[i]).all()


def test_a_residual_above_the_tolerance_is_reported():
    """``residual_tol`` between the members' residuals splits the batch: exactly those above it fail."""
    model = random_model(seed=7)
    ws = random_weights(8, seed=8)
    mus = np.geomspace(1e-2, 1e14, 8)
    res = design_many(model, ws, mu=mus, residual_tol=1.0).residual
    for w, mu, x in zip(ws, mus, res, strict=True):  # the residual design() reports, to rounding
        assert x == pytest.approx(design(model, w, mu=mu, method="doubling").residual, rel=1e-3, abs=1e-14)
    cut = float(np.sqrt(res.max() * res.min()))
    r = design_many(model, ws, mu=mus, residual_tol=cut)
    above = res > cut
    assert above.any() and not above.all()
    np.testing.assert_array_equal(r.ok, ~above)
    for i in np.flatnonzero(above):
        assert r.errors[i] == f"Riccati residual {res[i]:.3g} above residual_tol {cut:.3g}"
        assert np.isnan(r.K[i]).all() and r.residual[i] == res[i]
    for i in np.flatnonzero(~above):
        assert rel(r.K[i], design(model, ws[i], mu=mus[i], method="doubling").K) <= RTOL


def test_a_batch_in_chunks_is_the_batch_at_once(monkeypatch):
    """Large batches run chunk by chunk: members, failures and reasons do not depend on the chunking."""
    import rrlqr._batch as batch

    ex = examples.paper1()
    models = [ex.model.scaled(rho) for rho in (0.5, 1.0, 1.5)] + [unstabilizable(ex.model)] * 2
    models = models + models[:3]
    whole = design_many(models, ex.weights, mu=np.geomspace(1.0, 1e12, 8))
    monkeypatch.setattr(batch, "_CHUNK", 3)
    chunked = design_many(models, ex.weights, mu=np.geomspace(1.0, 1e12, 8))
    assert chunked.errors == whole.errors and whole.failed.tolist() == [3, 4]
    for name in ("K", "P", "L", "residual", "ok", "iterations"):
        np.testing.assert_array_equal(getattr(chunked, name), getattr(whole, name))


# --- the result -------------------------------------------------------------------------------------------
def test_the_result_is_read_only_and_indexable():
    ex = examples.paper1()
    r = design_many(ex.model, [ex.weights, ex.weights], mu=[1.0, 10.0], form="block", beta=1.2)
    assert len(r) == 2 and r.form == "block" and r.method == "doubling"
    np.testing.assert_array_equal(r.mu, [1.0, 10.0])
    np.testing.assert_array_equal(r.beta, [1.2, 1.2])
    for a in (r.K, r.P, r.L, r.iterations, r.residual, r.ok, r.mu, r.beta):
        assert not a.flags.writeable
    np.testing.assert_array_equal(r[-1].K, r.K[1])
    with pytest.raises(IndexError):
        r[2]
    assert np.isnan(design_many(ex.model, ex.weights, mu=1.0).beta).all()


# --- bad input: one clear ValueError -------------------------------------------------------------------
def _bad_calls():
    ex = examples.paper1()
    m, w = ex.model, ex.weights
    q = examples.quadrotor()
    return [
        (dict(model=m, weights=Weights.identity(3, 1), mu=1.0),
         r"^Q must have shape \(4, 4\), got \(3, 3\)$"),
        (dict(model=m, weights=[w, Weights.identity(4, 2)], mu=1.0),
         r"^weights\[1\]: R must have shape \(1, 1\), got \(2, 2\)$"),
        (dict(model=m, weights=[w, "w"], mu=1.0), r"^weights\[1\] must be a Weights, got str$"),
        (dict(model=m, weights=[], mu=1.0), r"^weights must hold at least one Weights"),
        (dict(model=m, weights=np.eye(4), mu=1.0), r"^weights must be a Weights or a sequence of them"),
        (dict(model=[m, q.model], weights=w, mu=1.0),
         r"^model\[1\] has \(n, m, V\) = \(8, 4, 2\), expected "),
        (dict(model=[m, "m"], weights=w, mu=1.0), r"^model\[1\] must be a PolytopicModel, got str$"),
        (dict(model="paper1", weights=w, mu=1.0), r"^model must be a PolytopicModel or a sequence of them"),
        (dict(model=[], weights=w, mu=1.0), r"^model must hold at least one PolytopicModel"),
        (dict(model=m, weights=w, mu=np.ones((2, 2))),
         r"^mu must be a number or a 1-D sequence .*shape \(2, 2\)"),
        (dict(model=m, weights=w, mu=[1.0, 2.0, -1.0]), r"^mu\[2\] must be a finite number > 0, got -1\.0$"),
        (dict(model=m, weights=w, mu=[np.nan]), r"^mu\[0\] must be a finite number > 0"),
        (dict(model=m, weights=w, mu=[]), r"^mu must hold at least one value"),
        (dict(model=m, weights=w, mu=["1", "2"]), r"^mu must be a number or a 1-D sequence"),
        (dict(model=m, weights=w, mu=[True, False]), r"^mu must be a number or a 1-D sequence"),
        (dict(model=m, weights=w, mu=[[1.0], [2.0, 3.0]]), r"^mu must be a number or a 1-D sequence"),
        (dict(model=m, weights=w, mu=0.0), r"^mu must be a finite number > 0, got 0\.0$"),
        (dict(model=m, weights=w, mu="1"), r"^mu must be a finite number > 0"),
        (dict(model=m, weights=[w, w], mu=[1.0, 2.0, 3.0]),
         r"^the batch sizes differ \(weights 2, mu 3\): give model, weights, mu and beta either once"),
        (dict(model=m, weights=w, mu=1.0, form="block"), r"^beta is required for the block form"),
        (dict(model=m, weights=w, mu=1.0, form="block", beta=[1.2, 1.0]),
         r"^beta\[1\] must be a finite number > 1, got 1\.0$"),
        (dict(model=m, weights=w, mu=1.0, form="open"), r"^form must be one of block, closed"),
        (dict(model=m, weights=w, mu=1.0, method="dare"),
         r"^method must be one of doubling, iterate.*not batched"),
        (dict(model=m, weights=w, mu=1.0, method="newton"), r"^method must be one of doubling, iterate, got"),
        (dict(model=m, weights=w, mu=1.0, on_failure="ignore"), r"^on_failure must be one of report, raise"),
        (dict(model=m, weights=w, mu=1.0, residual_tol=0.0), r"^residual_tol must be a finite number > 0"),
        (dict(model=m, weights=w, mu=1.0, tol=-1.0), r"^tol must be a finite number > 0"),
        (dict(model=m, weights=w, mu=1.0, max_iter=0), r"^max_iter must be an integer >= 1"),
        (dict(model=m, weights=w, mu=1.0, max_iter=2.5), r"^max_iter must be an integer >= 1"),
    ]


@pytest.mark.parametrize("case", range(len(_bad_calls())))
def test_bad_arguments_are_one_clear_value_error(case):
    kwargs, message = _bad_calls()[case]
    model, weights = kwargs.pop("model"), kwargs.pop("weights")
    with pytest.raises(ValueError, match=message) as info:
        design_many(model, weights, **kwargs)
    assert "\n" not in str(info.value)


# --- the tuner's designs are design_many's ----------------------------------------------------------------
@pytest.mark.parametrize("form", ["closed", "block"])
def test_the_tuners_batched_gains_are_design_manys(form):
    from rrlqr import vehicles
    from rrlqr._tune import _batched_gains
    from rrlqr.tuning import Knobs

    v = vehicles.px4()
    knobs = [Knobs(0.3, 3.0, 0.5, 2.0, beta=1.5), Knobs(30.0, 0.5, 2.0, 1.0, beta=2.0),
             Knobs(1e4, 100.0, 1.0, 1.0, beta=1.2)]
    ws = [k.weights(v.weights, [4, 5, 6, 7]) for k in knobs]
    mu, beta = np.array([k.mu for k in knobs]), np.array([k.beta for k in knobs])
    K, ok = _batched_gains(v.model, np.array([w.Q for w in ws]), np.array([w.R for w in ws]), form, mu, beta)
    r = design_many(v.model, ws, mu=mu, form=form, beta=beta)
    np.testing.assert_array_equal(ok, r.ok)
    assert ok.all()
    np.testing.assert_array_equal(K, r.K)
