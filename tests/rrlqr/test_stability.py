"""Spectral radius over the polytope and the margin search: the paper's Table 1."""

import numpy as np
import pytest

from rrlqr import PolytopicModel, Weights, design, examples
from rrlqr._stability import polytope_eigenvalues, robustness_margin, simplex_samples, spectral_radius


@pytest.mark.parametrize(("mu", "rho_bar"), [(1.0, 1.20730), (10.0, 1.75800), (1e5, 1.91290),
                                             (1e10, 1.91300), (1e12, 1.91300), (1.2e15, 1.91300)])
def test_table1_block_form(mu, rho_bar):
    """Example 1, block form, beta = 1.2, P0 = Q = I4, R = 1 (Table 1 of the paper).

    The last row is the text's "as mu increases, rho_bar converges to 1.9130" at its mu_bar = 1.2e15, with
    the recursion iterated as the paper does (that is where a literal block solve diverged).
    """
    ex = examples.paper1()
    res = robustness_margin(ex.model, ex.weights, form="block", mu=mu, beta=1.2, method="iterate",
                            rho_max=3.0, rho_step=0.01, tol=1e-5)
    assert abs(res.rho_bar - rho_bar) < 2e-3
    assert 0.999 < res.radius < 1.0  # the paper's ||nu_mu|| column: just inside the unit circle
    assert res.rho_unstable - res.rho_bar <= 1e-5


def test_margin_is_a_true_boundary():
    ex = examples.paper1()
    res = robustness_margin(ex.model, ex.weights, form="block", mu=1e5, beta=1.2, rho_max=3.0)
    for rho, stable in ((res.rho_bar, True), (res.rho_unstable, False)):
        scaled = ex.model.scaled(rho)
        K = design(scaled, ex.weights, form="block", mu=1e5, beta=1.2, method="dare").K
        assert (spectral_radius(scaled, K) < 1.0) is stable


def test_margin_of_an_uncontrollable_system_is_known():
    """With G = 0 no gain helps: the closed loop is F0 + rho F1 at the worst vertex, |0.5 + rho| < 1."""
    m = PolytopicModel([[0.5]], [[0.0]], [[[1.0]]], [[[0.0]]])
    w = Weights.identity(1, 1)
    # |0.5 + rho| < 1 only for rho < 0.5: the margin is 0.5 whatever happens above.
    res = robustness_margin(m, w, form="closed", mu=1.0, rho_max=2.0, rho_step=0.05, tol=1e-6)
    assert abs(res.rho_bar - 0.5) < 1e-5


def test_simplex_samples():
    s2 = simplex_samples(2, 11)
    assert s2.shape == (11, 2) and np.allclose(s2.sum(1), 1) and s2.min() >= 0
    s4 = simplex_samples(4, 50)
    assert np.allclose(s4.sum(1), 1) and s4.min() >= 0
    assert all(any(np.allclose(r, e) for r in s4) for e in np.eye(4))  # vertices included
    with pytest.raises(ValueError):
        simplex_samples(0)


def test_polytope_eigenvalues_at_vertices():
    ex = examples.paper1()
    K = design(ex.model, ex.weights, form="closed", mu=10.0).K
    ev = polytope_eigenvalues(ex.model, K, alpha=np.eye(2))
    for i in range(2):
        direct = np.linalg.eigvals(ex.model.F0 + ex.model.F[i] + (ex.model.G0 + ex.model.G[i]) @ K)
        np.testing.assert_allclose(np.sort(np.abs(ev[i])), np.sort(np.abs(direct)), rtol=1e-10)
