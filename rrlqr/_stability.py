"""Closed-loop analysis over the polytope and the robustness-margin search of Section V.

``spectral_radius`` evaluates ``max |eig(F(alpha) + G(alpha) K)|`` over the vertices and a dense sampling
of the simplex (a uniform 1-D grid when V = 2). This is the *time-invariant* check the paper uses (Figs. 1-2,
Table 1); a certificate for time-varying alpha needs a common Lyapunov matrix (see the LMI baselines).

``robustness_margin`` finds the largest ``rho`` such that, for every ``rho' <= rho``, the gain designed for
the vertices ``(rho' F_i, G_i)`` keeps the closed loop Schur stable over that polytope. Stability need not be
monotonic in rho, so the search scans a grid first and bisects only inside the first stable-to-unstable
interval.

Every eigenvalue here (and in the margins and the tuner's screen) comes from :func:`eigenvalues`, which
splits a stack of matrices into the diagonal blocks of its block-triangular form: the closed loop of a
vehicle whose axes are decoupled (and its delay chains) is three small eigenproblems, not one large one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csgraph

from ._model import PolytopicModel, Weights
from ._riccati import ConvergenceError, Form, Method, design
from ._validation import as_positive_scalar

__all__ = ["MarginResult", "eigenvalues", "polytope_eigenvalues", "radii", "robustness_margin",
           "simplex_samples", "spectral_radius"]


#: Entries of a matrix below this fraction of its largest entry do not couple its blocks
#: (:func:`eigenvalues`).
COUPLING_TOL = 1e-10


def _blocks(A: np.ndarray) -> list[np.ndarray]:
    """Index sets of the diagonal blocks of the block-triangular form of every ``A[..., :, :]`` at once.

    The strongly connected components of the graph with an edge ``i -> j`` wherever any of the matrices
    has ``|A[..., i, j]|`` above :data:`COUPLING_TOL` times that matrix's largest entry: after permuting by
    them every matrix is block triangular, so its eigenvalues are those of its diagonal blocks. The
    tolerance drops the round-off couplings a Riccati solver leaves between decoupled axes (about 1e-12
    of the gain): a backward error of that order (for a defective eigenvalue a forward error up to about
    its square root, 1e-5), below what the checks here resolve (margins to 1e-3). A stack with a
    non-finite entry is one block (numpy then refuses it as before).
    """
    N = A.shape[-1]
    mags = np.abs(A.reshape(-1, N, N))
    if not np.all(np.isfinite(mags)):
        return [np.arange(N)]
    top = mags.max(axis=(1, 2), keepdims=True, initial=0.0)  # per matrix: a large one hides no small one's
    pattern = np.any(mags > COUPLING_TOL * top, axis=0)
    count, label = csgraph.connected_components(pattern, directed=True, connection="strong")
    return [np.flatnonzero(label == c) for c in range(count)]


def eigenvalues(A: np.ndarray) -> np.ndarray:
    """Eigenvalues of a stack of square matrices ``A (..., N, N)``, shape ``(..., N)`` complex.

    The same values as :func:`numpy.linalg.eigvals` (in another order) computed block by block where the
    stack shares a reducible zero pattern (decoupled axes, delay chains): a closed loop of three decoupled
    axes costs three small eigenproblems instead of one three times their size.
    """
    A = np.asarray(A)
    blocks = _blocks(A) if A.shape[-1] > 1 else [np.arange(A.shape[-1])]
    if len(blocks) == 1:
        return np.linalg.eigvals(A).astype(complex)
    parts = [np.linalg.eigvals(A[..., b[:, None], b]) for b in blocks if len(b) > 1]
    single = np.array([b[0] for b in blocks if len(b) == 1], dtype=int)
    if len(single):  # a 1 x 1 block's eigenvalue is its entry
        parts.append(A[..., single, single].astype(complex))
    return np.concatenate(parts, axis=-1)


def radii(A: np.ndarray) -> np.ndarray:
    """Spectral radius of each matrix of ``A (..., N, N)``, shape ``(...)`` (:func:`eigenvalues`)."""
    A = np.asarray(A)
    if A.shape[-1] == 0:
        return np.zeros(A.shape[:-2])
    return np.abs(eigenvalues(A)).max(axis=-1)


def simplex_samples(V: int, points: int = 201, *, seed: int = 0) -> np.ndarray:
    """Points of the unit simplex Lambda_V, eq. (3), shape ``(P, V)``.

    For ``V == 1`` the single point ``[1]``; for ``V == 2`` a uniform grid of ``points`` values of
    ``alpha_1`` in [0, 1] (vertices included); for ``V > 2`` the vertices, the edge midpoints, the centroid
    and ``points`` seeded uniform (Dirichlet(1)) samples.
    """
    if V < 1:
        raise ValueError(f"V must be >= 1, got {V}")
    if points < 2:
        raise ValueError(f"points must be >= 2, got {points}")
    if V == 1:
        return np.ones((1, 1))
    if V == 2:
        t = np.linspace(0.0, 1.0, points)
        return np.column_stack([t, 1.0 - t])
    eye = np.eye(V)
    i, j = np.triu_indices(V, 1)
    mids = 0.5 * (eye[i] + eye[j])
    rng = np.random.default_rng(seed)
    rand = rng.dirichlet(np.ones(V), size=points)
    return np.vstack([eye, mids, np.full((1, V), 1.0 / V), rand])


def polytope_eigenvalues(model: PolytopicModel, K: np.ndarray, *, points: int = 201,
                         alpha: np.ndarray | None = None) -> np.ndarray:
    """Closed-loop eigenvalues of ``F(alpha) + G(alpha) K`` at simplex points, shape ``(P, n)`` complex.

    Parameters
    ----------
    model : PolytopicModel
    K : (m, n) array_like
        State feedback, ``u = K x``.
    points : int
        Sampling density passed to :func:`simplex_samples` when ``alpha`` is not given.
    alpha : (P, V) array_like, optional
        Explicit simplex points.
    """
    a = simplex_samples(model.V, points) if alpha is None else np.asarray(alpha, dtype=float)
    return eigenvalues(model.closed_loop(K, a))


def spectral_radius(model: PolytopicModel, K: np.ndarray, *, points: int = 201) -> float:
    """Largest closed-loop ``|eigenvalue|`` over the polytope (vertices plus sampling); ``< 1`` is Schur."""
    return float(np.abs(polytope_eigenvalues(model, K, points=points)).max())


@dataclass(frozen=True, eq=False)
class MarginResult:
    """Outcome of :func:`robustness_margin`.

    Attributes
    ----------
    rho_bar : float
        Largest rho found with every scanned/bisected ``rho' <= rho_bar`` stable.
    radius : float
        Stability measure at ``rho_bar``: by default the closed-loop spectral radius (the paper's
        ``||nu_mu||`` of Table 1); the value of the ``stability`` callable when one is given.
    rho_unstable : float
        The nearest rho above ``rho_bar`` found unstable (``inf`` if none up to ``rho_max``).
    scanned_rho, scanned_radius : ndarray
        The scan grid and the measure at each point (``inf`` where the design failed).
    evaluations : int
        Designs performed.
    K : (m, n) ndarray or None
        The gain designed at ``rho_bar`` (``None`` when the design failed already at rho = 0).
    """

    rho_bar: float
    radius: float
    rho_unstable: float
    scanned_rho: np.ndarray
    scanned_radius: np.ndarray
    evaluations: int
    K: np.ndarray | None = None

    @property
    def reached_limit(self) -> bool:
        """True when no unstable rho was found up to ``rho_max``: the margin is *at least* ``rho_bar``."""
        return not np.isfinite(self.rho_unstable)


def robustness_margin(model: PolytopicModel, weights: Weights | None = None, *, form: Form = "closed",
                      mu: float | None = None, beta: float | None = None, method: Method = "dare",
                      rho_max: float = 20.0, rho_step: float = 0.05, tol: float = 1e-5, points: int = 201,
                      progress: Callable[[int, int], None] | None = None,
                      design_fn: Callable[[float], np.ndarray | None] | None = None,
                      stability: Callable[[PolytopicModel, np.ndarray], float] | None = None) -> MarginResult:
    """Robustness margin of a design, as in the paper's Table 1 and Example 2.

    By default the design is the regulator (:func:`rrlqr.design` with ``weights``, ``form``, ``mu``,
    ``beta``, ``method``) and the test is the spectral radius over the polytope; ``design_fn`` and
    ``stability`` replace either, so that the regulator and every baseline share this one search.

    Parameters
    ----------
    model : PolytopicModel
        The model with unscaled vertices ``(F_i, G_i)``; rho multiplies the ``F_i``.
    weights : Weights, optional
        Required unless ``design_fn`` is given.
    form, mu, beta, method
        Design settings, as in :func:`rrlqr.design` (``mu`` required unless ``design_fn`` is given).
    rho_max : float
        Largest rho scanned (the last scan point is ``rho_max`` itself). When every scanned rho is stable,
        ``rho_bar = rho_max`` is a lower bound only (:attr:`MarginResult.reached_limit`).
    rho_step : float
        Scan step. A stability window narrower than the step can be missed; the bisection then refines
        the first unstable interval to ``tol``.
    tol : float
        Bisection tolerance on rho.
    points : int
        Simplex sampling density for the default spectral-radius test.
    progress : callable, optional
        Called as ``progress(done, total)`` after each design (total is an estimate during the scan).
    design_fn : callable, optional
        ``design_fn(rho) -> K (m, n)`` for the vertices ``(rho F_i, G_i)``, or ``None`` when the design
        fails (infeasible, solver error). May also raise :class:`rrlqr.ConvergenceError` (a failure).
    stability : callable, optional
        ``stability(scaled_model, K) -> float``, stable when ``< 1`` (``inf`` for "not certified"), e.g.
        the rate bound of a quadratic-stability certificate. Default: :func:`spectral_radius` with
        ``points``.

    Returns
    -------
    MarginResult
        A design that fails counts as unstable.
    """
    rho_max = as_positive_scalar("rho_max", rho_max)
    rho_step = as_positive_scalar("rho_step", rho_step)
    tol = as_positive_scalar("tol", tol)
    if design_fn is None:
        if weights is None or mu is None:
            raise ValueError("weights and mu are required unless design_fn is given")

        def design_fn(rho: float) -> np.ndarray:
            return design(model.scaled(rho), weights, form=form, mu=mu, beta=beta, method=method).K

    if stability is None:

        def stability(scaled: PolytopicModel, K: np.ndarray) -> float:
            return spectral_radius(scaled, K, points=points)

    count = 0
    n_scan = int(np.ceil(rho_max / rho_step))
    n_bisect = int(np.ceil(np.log2(max(rho_step / tol, 2.0))))
    total = n_scan + n_bisect
    gains: dict[float, np.ndarray] = {}

    def radius_at(rho: float) -> float:
        nonlocal count
        count += 1
        try:
            K = design_fn(rho)
            if K is None:
                value = float("inf")
            else:
                value = float(stability(model.scaled(rho), K))
                gains[rho] = K
        except ConvergenceError:
            value = float("inf")
        if progress is not None:
            progress(count, total)
        return value

    grid = np.minimum(rho_step * np.arange(1, n_scan + 1), rho_max)
    radii = []
    lo, lo_radius, hi = 0.0, radius_at(0.0), float("inf")
    if not lo_radius < 1.0:
        return MarginResult(0.0, lo_radius, 0.0, np.array([0.0]), np.array([lo_radius]), count, None)
    for rho in grid:
        r = radius_at(float(rho))
        radii.append(r)
        if r < 1.0:
            lo, lo_radius = float(rho), r
        else:
            hi = float(rho)
            break
    if np.isfinite(hi):
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            r = radius_at(mid)
            if r < 1.0:
                lo, lo_radius = mid, r
            else:
                hi = mid
    scanned = grid[: len(radii)]
    if progress is not None:
        progress(total, total)
    return MarginResult(lo, lo_radius, hi, scanned, np.asarray(radii), count, gains.get(lo))
