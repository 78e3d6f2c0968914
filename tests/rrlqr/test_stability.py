"""Spectral radius over the polytope and the margin search: the paper's Table 1."""

import numpy as np
import pytest

from rrlqr import ConvergenceError, PolytopicModel, Weights, design, examples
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


# --- the search's edges: a scripted design and stability measure make the true margin known exactly -------
def _search(threshold_fn, **kw):
    """Margin search on a dummy 1-state model whose 'gain' is rho itself and whose measure is scripted."""
    m = PolytopicModel([[0.5]], [[1.0]], [[[1.0]]], [[[0.0]]])
    kw.setdefault("rho_max", 2.0)
    kw.setdefault("rho_step", 0.1)
    kw.setdefault("tol", 1e-6)
    return robustness_margin(m, design_fn=lambda rho: np.array([[rho]]),
                             stability=lambda scaled, K: threshold_fn(float(K[0, 0])), **kw)


def test_an_instability_in_the_first_scan_step_is_bisected():
    res = _search(lambda rho: rho / 0.03)  # stable for rho < 0.03 only, inside the first step (0.1)
    assert res.rho_bar < 0.03 <= res.rho_unstable
    assert res.rho_unstable - res.rho_bar <= 1e-6
    assert res.K is not None and res.K[0, 0] == res.rho_bar  # the gain designed at rho_bar
    assert res.radius == res.rho_bar / 0.03


def test_unstable_at_zero_gives_a_zero_margin():
    res = _search(lambda rho: 2.0)
    assert res.rho_bar == 0.0 and res.rho_unstable == 0.0 and res.K is None and not res.reached_limit


@pytest.mark.parametrize("tol", [1e-3, 1e-7])
def test_bisection_stops_within_tol_of_the_true_boundary(tol):
    res = _search(lambda rho: rho / 1.2345678, tol=tol)
    assert res.rho_bar < 1.2345678 <= res.rho_unstable
    assert res.rho_unstable - res.rho_bar <= tol
    assert res.rho_unstable - res.rho_bar > tol / 4  # it stops once within tol, not long after


def test_a_design_that_fails_inside_the_search_counts_as_unstable():
    m = PolytopicModel([[0.5]], [[1.0]], [[[1.0]]], [[[0.0]]])

    def design_fn(rho):
        if 0.7 <= rho <= 0.8:
            return None
        if 0.4 <= rho <= 0.5:
            raise ConvergenceError("scripted failure", iterations=1, residual=float("inf"))
        return np.array([[rho]])

    res = robustness_margin(m, design_fn=design_fn, stability=lambda s, K: 0.5, rho_max=2.0, rho_step=0.1,
                            tol=1e-6)
    assert res.rho_bar < 0.4 <= res.rho_unstable and res.rho_unstable - res.rho_bar <= 1e-6
    assert np.isinf(res.scanned_radius[-1])


def test_only_the_first_unstable_interval_counts():
    res = _search(lambda rho: 2.0 if 0.55 <= rho <= 0.65 else 0.5)  # stable again above 0.65
    assert res.rho_bar < 0.55 <= res.rho_unstable <= 0.6


@pytest.mark.parametrize(("rho_max", "rho_step"), [(2.0, 0.1), (1.05, 0.1), (0.3, 0.7)])
def test_reaching_rho_max_is_reported_as_a_lower_bound(rho_max, rho_step):
    res = _search(lambda rho: 0.5, rho_max=rho_max, rho_step=rho_step)
    assert res.reached_limit and np.isinf(res.rho_unstable)
    assert res.rho_bar == rho_max  # the last point scanned is the limit itself, never beyond it
    assert res.scanned_rho.max() == rho_max
    assert np.all(np.diff(res.scanned_rho) > 0) and np.all(np.diff(res.scanned_rho) <= rho_step + 1e-12)


@pytest.mark.parametrize("name", ["rho_max", "rho_step", "tol"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_search_settings_must_be_positive_and_finite(name, value):
    with pytest.raises(ValueError, match=name):
        _search(lambda rho: 0.5, **{name: value})


def test_search_needs_weights_and_mu_without_a_design_function():
    ex = examples.paper1()
    with pytest.raises(ValueError, match="weights and mu"):
        robustness_margin(ex.model, None, mu=1.0)
    with pytest.raises(ValueError, match="weights and mu"):
        robustness_margin(ex.model, ex.weights)


def test_progress_reports_every_design_and_finishes():
    calls = []
    res = _search(lambda rho: rho / 0.5, progress=lambda done, total: calls.append((done, total)))
    dones = [d for d, _ in calls]
    assert dones[:-1] == list(range(1, res.evaluations + 1))
    assert calls[-1][0] == calls[-1][1]


def test_default_measure_is_the_spectral_radius_with_the_given_points():
    """With G = 0 the gain does nothing: the radius is |0.5 + rho| at the worst vertex, for any grid."""
    m = PolytopicModel([[0.5]], [[0.0]], [[[1.0]], [[-1.0]]], [[[0.0]], [[0.0]]])
    res = robustness_margin(m, Weights.identity(1, 1), form="closed", mu=1.0, rho_max=1.0, rho_step=0.1,
                            tol=1e-6, points=3)
    assert abs(res.rho_bar - 0.5) < 1e-6 and abs(res.radius - (0.5 + res.rho_bar)) < 1e-9


def test_simplex_samples_counts_and_determinism():
    assert simplex_samples(1).tolist() == [[1.0]]
    s2 = simplex_samples(2, 5)
    np.testing.assert_allclose(s2[:, 0], [0, 0.25, 0.5, 0.75, 1.0])
    s3 = simplex_samples(3, 7, seed=4)
    assert s3.shape == (3 + 3 + 1 + 7, 3)
    np.testing.assert_allclose(s3[6], np.full(3, 1 / 3))
    np.testing.assert_array_equal(s3, simplex_samples(3, 7, seed=4))
    assert not np.array_equal(s3[7:], simplex_samples(3, 7, seed=5)[7:])
    with pytest.raises(ValueError, match="points must be >= 2"):
        simplex_samples(2, 1)


def test_spectral_radius_is_the_largest_over_the_samples():
    ex = examples.paper1()
    K = design(ex.model, ex.weights, form="closed", mu=10.0).K
    ev = polytope_eigenvalues(ex.model, K, points=11)
    assert ev.shape == (11, 4)
    assert spectral_radius(ex.model, K, points=11) == np.abs(ev).max()
    assert spectral_radius(ex.model, K, points=11) >= np.abs(polytope_eigenvalues(ex.model, K,
                                                                                  alpha=np.eye(2))).max()


def test_a_radius_of_exactly_one_is_not_stable():
    """Schur stability is |eig| < 1 strictly, in the scan and in the bisection."""
    res = _search(lambda rho: 1.0 if rho >= 0.5 else 0.5, rho_step=0.1, tol=1e-6)
    assert res.rho_bar < 0.5 <= res.rho_unstable and res.rho_unstable - res.rho_bar <= 1e-6
    res = _search(lambda rho: 1.0 if rho >= 0.45 else 0.5, rho_step=0.1, tol=1e-6)  # inside a scan step
    assert res.rho_bar < 0.45 <= res.rho_unstable


def test_scan_records_and_progress_estimate():
    calls = []
    res = _search(lambda rho: rho / 0.73, rho_step=0.1, tol=1e-6,
                  progress=lambda done, total: calls.append((done, total)))
    np.testing.assert_allclose(res.scanned_radius, res.scanned_rho / 0.73)
    np.testing.assert_allclose(res.scanned_rho, 0.1 * np.arange(1, len(res.scanned_rho) + 1))
    assert res.scanned_rho[-1] == pytest.approx(0.8)  # the scan stops at the first unstable point
    totals = {total for _, total in calls}
    assert len(totals) == 1 and res.evaluations <= totals.pop()  # one estimate, an upper bound


# --- eigenvalues block by block ---------------------------------------------------------------------------
def _sorted(ev: np.ndarray) -> np.ndarray:
    return np.sort_complex(np.round(ev, 10))


def test_block_eigenvalues_equal_numpys_on_decoupled_and_triangular_stacks():
    from rrlqr._stability import _blocks, eigenvalues, radii

    rng = np.random.default_rng(3)
    sizes = (4, 1, 3)
    N = sum(sizes)
    A = np.zeros((5, 2, N, N))
    start = 0
    for s in sizes:  # three decoupled diagonal blocks
        A[..., start:start + s, start:start + s] = rng.normal(size=(5, 2, s, s))
        start += s
    perm = rng.permutation(N)  # hidden behind a permutation
    A = A[..., perm[:, None], perm]
    assert sorted(len(b) for b in _blocks(A)) == [1, 3, 4]
    for ev, ref in zip(eigenvalues(A).reshape(-1, N), np.linalg.eigvals(A).reshape(-1, N), strict=True):
        np.testing.assert_allclose(_sorted(ev), _sorted(ref), atol=1e-9)
    # a one-way coupling keeps the blocks (block triangular), a two-way one joins them
    T = A.copy()
    i, j = perm.tolist().index(0), perm.tolist().index(5)
    T[..., i, j] = 7.0
    assert len(_blocks(T)) == 3
    np.testing.assert_allclose(radii(T), np.abs(np.linalg.eigvals(T)).max(axis=-1), rtol=1e-12)
    T[..., j, i] = -3.0
    assert len(_blocks(T)) == 2
    np.testing.assert_allclose(radii(T), np.abs(np.linalg.eigvals(T)).max(axis=-1), rtol=1e-12)


def test_round_off_couplings_do_not_join_blocks_but_real_ones_do():
    from rrlqr._stability import COUPLING_TOL, _blocks, radii

    A = np.diag([0.5, 0.9])
    A[0, 1] = A[1, 0] = 0.1 * COUPLING_TOL  # round off: two blocks, radius within the backward error
    assert len(_blocks(A)) == 2
    assert abs(radii(A) - np.abs(np.linalg.eigvals(A)).max()) < 1e-12
    assert len(_blocks(1e6 * A)) == 2  # the tolerance is relative to the matrices' size
    A[0, 1] = A[1, 0] = 10 * COUPLING_TOL
    assert len(_blocks(A)) == 1


def test_a_stack_with_nan_is_taken_whole():
    from rrlqr._stability import _blocks

    A = np.diag([0.5, 0.9])
    A[0, 1] = np.nan
    assert len(_blocks(A)) == 1


def test_the_margins_of_a_decoupled_design_are_those_of_its_axes():
    """Two identical decoupled axes: the spectral radius and delay margin of the pair are the single
    axis's (computed without the block split, on the axis alone)."""
    from rrlqr._margins import _delayed_loops
    from rrlqr._stability import radii

    F1 = np.array([[1.0, 0.01], [0.0, 0.95]])
    G1 = np.array([[0.0], [0.05]])
    K1 = np.array([[-3.0, -4.0]])
    F = np.kron(np.eye(2), F1)
    G = np.kron(np.eye(2), G1)
    K = np.kron(np.eye(2), K1)
    for d in range(0, 6):
        whole = radii(_delayed_loops(F, G, K, d) if d else F + G @ K)
        axis = np.abs(np.linalg.eigvals(_delayed_loops(F1, G1, K1, d) if d else F1 + G1 @ K1)).max()
        assert abs(whole - axis) < 1e-10, d


def test_a_large_matrix_in_the_stack_hides_no_small_ones_coupling():
    from rrlqr._stability import radii

    rotation = np.array([[0.5, 0.9], [-0.9, 0.5]])  # |eig| = 1.03: unstable, through its coupling
    A = np.stack([rotation, np.diag([1e11, 0.0])])
    np.testing.assert_allclose(radii(A), np.abs(np.linalg.eigvals(A)).max(axis=-1), rtol=1e-12)
    assert radii(A)[0] > 1.0


def test_eigenvalues_of_empty_and_non_finite_stacks_behave_as_numpys():
    from rrlqr._stability import eigenvalues, radii

    assert eigenvalues(np.zeros((3, 0, 0))).shape == (3, 0)
    assert radii(np.zeros((3, 0, 0))).shape == (3,)
    assert eigenvalues(np.zeros((0, 4, 4))).shape == (0, 4)
    assert eigenvalues(np.diag([1.0, 2.0])).dtype.kind == "c"
    A = np.diag([0.5, 0.9, 0.1])
    A[0, 2] = np.inf
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.eigvals(A)
    with pytest.raises(np.linalg.LinAlgError):
        eigenvalues(A)
