"""The robust recursive regulator: Lemma 3 (block form), Theorem 1 (closed form) and Theorem 2 (DARE).

Notation follows the paper. For a model with V vertices,

* ``F_hat_V = V [F_1; ...; F_V]`` (nV, n) and ``G_hat_V = V [G_1; ...; G_V]`` (nV, m), eq. (15);
* ``Phi = mu^-1 (1 - 1/beta) I_nV`` and ``Sigma = (beta mu)^-1 I_nV`` in the block form (Lemma 3);
* ``Sigma = mu_bar^-1 I_nV`` in the closed form (Theorem 1).

Numerics
--------
Written literally, Theorem 1 inverts ``Sigma + G_hat_V R^-1 G_hat_V^T`` (nV x nV, rank m), whose condition
number grows like ``mu_bar``: the gains are wrong from ``mu_bar ~ 1e10`` on. With ``s = 1/mu_bar`` the
push-through identity ``R^-1 G^T (s I + G R^-1 G^T)^-1 = (s R + G^T G)^-1 G^T`` shows that Theorem 1 is the
regularized least-squares problem

    K2 = argmin_K ||F_hat_V - G_hat_V K||^2 + s ||R^{1/2} K||^2,

and that, after scaling the cost by ``s`` (``P_tilde = s P``), eqs. (17)-(19) are the Riccati recursion of
``(F_bar, G0, Q_tilde, R_tilde)`` with

    F_bar = F0 - G0 K2,  R_tilde = s R + G_hat_V^T G_hat_V = s R_bar^-1,
    Q_tilde = s Q + (residual Gram matrix of the least-squares problem) = s Q_bar,

and ``K = -(R_tilde + G0^T P_tilde G0)^-1 G0^T P_tilde F_bar - K2``. One QR factorization of the stacked
``[G_hat_V, F_hat_V; sqrt(s) R^{1/2}, 0]`` gives ``K2``, ``R_tilde`` and ``Q_tilde`` (a square-root form), so
no ill-conditioned matrix is ever inverted and ``mu_bar`` from 1e-2 to 1e16 gives consistent gains.

The block form (Lemma 3) gets the same care. Solved literally, its 7x7 block matrix holds ``Phi`` and
``Sigma`` of size ``1/mu`` next to entries of size one; LU with partial pivoting then loses about
``log10(mu)`` digits per step, and from ``mu ~ 1e12`` the recursion can leave the positive-definite cone and
diverge (Example 1 at ``rho = 1.3``, ``mu = 1.2e15``). Eliminating ``x_{k+1}`` from (15) instead shows that
each step of the block form is the Riccati step of the LQR of ``x_{k+1} = F0 x + G0 u + v`` with a
fictitious input ``v`` weighted by ``w V I_n`` (``w = beta mu / (beta - 1)``, the ``W(lambda)`` of
Lemma 1) and the vertex penalty weighted by ``lambda = beta mu``. Scaled by ``s = 1/mu`` like the closed
form, that is the recursion of ``(F0 - G0 K2, [G0, I_n], Q_tilde, diag(R_tilde, c I_n))`` with
``c = beta V / (beta - 1)``, where ``K2``, ``R_tilde`` and ``Q_tilde`` come from the same square-root
least-squares problem with the weight ``beta``. All of its entries are of size one whatever ``mu``, so
:func:`block_step`, the iteration and both DARE solvers use it, and they agree for every ``mu`` from 1e-2
to 1e16. The literal 7x7 solve survives only in the tests, as an independent check at moderate ``mu``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
import scipy.linalg as sla
from scipy.linalg import lapack as _lapack

from ._model import PolytopicModel, TimeVaryingModel, Weights
from ._validation import as_positive_scalar, read_only

__all__ = [
    "ConvergenceError",
    "Form",
    "HorizonResult",
    "Method",
    "RegulatorResult",
    "block_step",
    "closed_step",
    "design",
    "finite_horizon",
    "nominal_lqr",
    "riccati_map",
]

Form = Literal["block", "closed"]
Method = Literal["iterate", "dare", "doubling"]
_FORMS = ("block", "closed")
_METHODS = ("iterate", "dare", "doubling")


class ConvergenceError(np.linalg.LinAlgError):
    """The Riccati iteration did not converge; ``iterations`` and ``residual`` say how far it got."""

    def __init__(self, message: str, *, iterations: int, residual: float) -> None:
        super().__init__(message)
        self.iterations = iterations
        self.residual = residual


@dataclass(frozen=True, eq=False)
class RegulatorResult:
    """A converged infinite-horizon design.

    Attributes
    ----------
    K : (m, n) ndarray
        Feedback gain, ``u_k = K x_k``.
    P : (n, n) ndarray
        Converged cost matrix (unscaled: the paper's ``P``).
    L : (n, n) ndarray
        ``L`` of eq. (14)/(17): the predicted closed loop ``x_{k+1} = L x_k`` of the design.
    iterations : int
        Riccati iterations performed (0 for the DARE).
    residual : float
        Relative fixed-point residual ``||T(P) - P||_F / ||P||_F`` of the form's one-step map ``T``.
    form, method : str
        Which form and which solver produced the result.
    mu, beta : float
        The penalty (Lemma 3's ``mu`` or Theorem 1's ``mu_bar``) and ``beta`` (``nan`` for the closed form).
    """

    K: np.ndarray
    P: np.ndarray
    L: np.ndarray
    iterations: int
    residual: float
    form: str
    method: str
    mu: float
    beta: float


@dataclass(frozen=True, eq=False)
class HorizonResult:
    """A finite-horizon design: gains ``K[k]`` (N, m, n), ``L[k]`` (N, n, n) and ``P[k]`` (N+1, n, n).

    ``P[N]`` is the terminal weight; ``K[0]`` is the gain applied first.
    """

    K: np.ndarray
    L: np.ndarray
    P: np.ndarray
    form: str
    mu: float
    beta: float


# ---------------------------------------------------------------------------------------------------------
# Small dense kernels. The matrices here are a few rows wide, so the cost of one design is the number of
# calls, not the flops: LAPACK is called directly (``np.linalg.solve`` and ``scipy.linalg`` add 5-15 us of
# argument handling per call) and products are the ``ndarray.dot`` method (``@`` and ``np.dot`` cost more
# on small operands); ``x.dot(x)`` of a raveled ``x`` is the squared Frobenius norm (``np.vdot`` without
# its dispatch).
# ---------------------------------------------------------------------------------------------------------
_gesv = _lapack.dgesv
_geqrf = _lapack.dgeqrf
_trtrs = _lapack.dtrtrs
_potrf = _lapack.dpotrf
_TINY = np.finfo(float).tiny
#: The doubling stops once ``sqrt(n) ||A_{k+1}||_F^2`` is at most this share of its tolerance (its error
#: bound, :func:`_doubling`); 0 leaves only the rule on the change of ``H``.
ERROR_BOUND_SHARE = 0.5


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^-1 b`` by LAPACK ``dgesv`` (LU with partial pivoting, what :func:`numpy.linalg.solve` calls).

    When ``dgesv`` reports a zero pivot (a singular or non-finite ``a``) the call is repeated by
    :func:`numpy.linalg.solve`, so the outcome of those cases (its ``LinAlgError``, or NaN) is numpy's.
    """
    x, info = _gesv(a, b)[2:]
    if info:
        return np.linalg.solve(a, b)
    return x


def _symmetrized(a: np.ndarray) -> np.ndarray:
    """``(a + a^T) / 2`` of a C-contiguous square ``a``, as a new array, entry for entry the same.

    numpy adds a transposed view slowly on small arrays; copying it first into the result is cheaper.
    """
    s = np.empty(a.shape)
    s[...] = a.T
    s += a
    s *= 0.5
    return s


@functools.lru_cache(maxsize=32)
def _eye(n: int) -> np.ndarray:
    """A read-only ``(n, n)`` identity, built once per size."""
    return read_only(np.eye(n))


@functools.lru_cache(maxsize=32)
def _upper(n: int) -> np.ndarray:
    """A read-only ``(n, n)`` mask of ones on and above the diagonal (``np.triu`` without its overhead)."""
    return read_only(np.triu(np.ones((n, n))))


def _check_form(form: str) -> str:
    if form not in _FORMS:
        raise ValueError(f"form must be one of {', '.join(_FORMS)}, got {form!r}")
    return form


def _check_penalties(form: str, mu: float, beta: float | None) -> tuple[float, float]:
    mu = as_positive_scalar("mu", mu)
    if form == "block":
        if beta is None:
            raise ValueError("beta is required for the block form (beta > 1)")
        b = as_positive_scalar("beta", beta, greater_than=1.0)
        return mu, b
    return mu, float("nan")


def _hat(model: PolytopicModel) -> tuple[np.ndarray, np.ndarray]:
    """``F_hat_V`` (nV, n) and ``G_hat_V`` (nV, m) of eq. (15)."""
    V = model.V
    return V * model.F.reshape(V * model.n, model.n), V * model.G.reshape(V * model.n, model.m)


# ---------------------------------------------------------------------------------------------------------
# The scaled Riccati data shared by the closed-form recursion and both DAREs.
# ---------------------------------------------------------------------------------------------------------
class _Data(NamedTuple):
    """Riccati data of one step, scaled by ``s``: ``P_tilde = s P`` (a named tuple: built once per design, and
    a tuple is built faster than a frozen dataclass).

    ``A (n, n)``, ``B (n, p)``, ``Q (n, n)``, ``R (p, p)`` define ``P = Q + A^T P A - A^T P B (R + B^T P B)^-1
    B^T P A``; the gain on the model's input is ``K = Kb[:m] - K2`` with ``Kb = -(R + B^T P B)^-1 B^T P A``.
    """

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    K2: np.ndarray
    s: float
    m: int


def _penalized_lsq(model: PolytopicModel, weight: float, s: float, R: np.ndarray, Q: np.ndarray):
    """Square-root solution of ``min_K weight ||F_hat_V - G_hat_V K||^2 + s ||R^1/2 K||^2``.

    Returns ``K2 (m, n)``, ``R_tilde = weight G_hat_V^T G_hat_V + s R`` and ``Q_tilde = s Q + residual
    Gram``; ``F_hat_V``, ``G_hat_V`` as :func:`_hat` gives them, written straight into the stack.
    """
    V, n, m = model.V, model.n, model.m
    U, info = _potrf(R)  # R = U^T U, U upper triangular (the strict lower part cleared)
    if info:
        raise np.linalg.LinAlgError("R is not positive definite")
    rows = V * n
    stacked = np.zeros((rows + m, m + n), order="F")
    top = stacked[:rows]
    np.multiply(model.G.reshape(rows, m), V, out=top[:, :m])  # [G_hat_V, F_hat_V]
    np.multiply(model.F.reshape(rows, n), V, out=top[:, m:])
    if weight != 1.0:
        top *= math.sqrt(weight)
    stacked[rows:, :m] = math.sqrt(s) * U
    # T = the (m + n) x (m + n) triangular factor (the stack has nV + m >= n + m rows): LAPACK's dgeqrf,
    # which numpy.linalg.qr(mode="r") also calls
    T, _, _, info = _geqrf(stacked, overwrite_a=1)
    if info:  # pragma: no cover - dgeqrf reports only illegal arguments
        raise np.linalg.LinAlgError(f"QR factorization failed (dgeqrf info {info})")
    T11 = T[:m, :m] * _upper(m)
    T12 = T[:m, m:]
    T22 = T[m:m + n, m:] * _upper(n)
    K2, info = _trtrs(T11, T12)
    if info:
        raise np.linalg.LinAlgError(f"singular matrix: resolution failed at diagonal {info - 1}")
    return K2, T11.T.dot(T11), s * Q + T22.T.dot(T22)


def _closed_data(model: PolytopicModel, Q: np.ndarray, R: np.ndarray, mu_bar: float) -> _Data:
    s = 1.0 / mu_bar
    K2, Rt, Qt = _penalized_lsq(model, 1.0, s, R, Q)
    return _Data(model.F0 - model.G0.dot(K2), model.G0, Qt, Rt, K2, s, model.m)


def _block_data(model: PolytopicModel, Q: np.ndarray, R: np.ndarray, mu: float, beta: float) -> _Data:
    """The block form as an LQR with the fictitious input ``v = x_{k+1} - F0 x - G0 u`` (scaled by 1/mu)."""
    s = 1.0 / mu
    n, m = model.n, model.m
    K2, Rt, Qt = _penalized_lsq(model, beta, s, R, Q)
    c = beta * model.V / (beta - 1.0)
    B = np.zeros((n, m + n))
    B[:, :m] = model.G0
    B[:, m:] = _eye(n)
    Raug = np.zeros((m + n, m + n))
    Raug[:m, :m] = Rt
    Raug[m:, m:] = c * _eye(n)
    return _Data(model.F0 - model.G0.dot(K2), B, Qt, Raug, K2, s, m)


def _data(model: PolytopicModel, Q: np.ndarray, R: np.ndarray, form: str, mu: float, beta: float) -> _Data:
    return _closed_data(model, Q, R, mu) if form == "closed" else _block_data(model, Q, R, mu, beta)


def _data_step(d: _Data, Pt: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One scaled Riccati step: ``(Kb, A + B Kb, P_tilde_k)``, the last symmetric by construction."""
    A, B, R = d.A, d.B, d.R
    BtP = B.T.dot(Pt)
    Kb = -_solve(R + BtP.dot(B), BtP.dot(A))
    Acl = A + B.dot(Kb)
    Pn = d.Q + Kb.T.dot(R.dot(Kb)) + Acl.T.dot(Pt.dot(Acl))
    return Kb, Acl, _symmetrized(Pn)


# ---------------------------------------------------------------------------------------------------------
# One step of each form (public: the building blocks of the recursion).
# ---------------------------------------------------------------------------------------------------------
def closed_step(model: PolytopicModel, Q: np.ndarray, R: np.ndarray, P_next: np.ndarray, *,
                mu_bar: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step of Theorem 1, eqs. (17)-(19).

    Parameters
    ----------
    model : PolytopicModel
        The model at step k.
    Q : (n, n) ndarray
        State weight ``Q_k`` (symmetric positive definite).
    R : (m, m) ndarray
        Input weight ``R_k`` (symmetric positive definite).
    P_next : (n, n) ndarray
        ``P_{k+1}``.
    mu_bar : float
        Penalty ``mu_bar > 0`` (``Sigma = mu_bar^-1 I``).

    Returns
    -------
    L : (n, n) ndarray
        Eq. (17); it equals ``F0 + G0 K``.
    K : (m, n) ndarray
        Eq. (18).
    P : (n, n) ndarray
        Eq. (19), ``P_k``.
    """
    mu_bar = as_positive_scalar("mu_bar", mu_bar)
    d = _closed_data(model, np.asarray(Q, float), np.asarray(R, float), mu_bar)
    return _scaled_step(d, model)(np.asarray(P_next, float))


def block_step(model: PolytopicModel, Q: np.ndarray, R: np.ndarray, P_next: np.ndarray, *,
               mu: float, beta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step of Lemma 3: solve the block system (15) for ``(L_k, K_k, P_k)``.

    Parameters
    ----------
    model : PolytopicModel
        The model at step k.
    Q, R : ndarray
        Weights ``Q_k (n, n)`` and ``R_k (m, m)``, symmetric positive definite.
    P_next : (n, n) ndarray
        ``P_{k+1}``, symmetric positive definite.
    mu : float
        Penalty ``mu > 0``.
    beta : float
        ``beta > 1`` (the Lagrange multiplier is approximated by ``lambda = beta mu``, Remark 2).

    Returns
    -------
    L, K, P : ndarray
        ``L_k (n, n)``, ``K_k (m, n)``, ``P_k (n, n)`` of eq. (15).
    """
    mu, beta = _check_penalties("block", mu, beta)
    d = _block_data(model, np.asarray(Q, float), np.asarray(R, float), mu, beta)
    return _scaled_step(d, model)(np.asarray(P_next, float))


# ---------------------------------------------------------------------------------------------------------
# Recursions.
# ---------------------------------------------------------------------------------------------------------
def _scaled_step(d: _Data, model: PolytopicModel):
    """The one-step map ``P_{k+1} -> (L_k, K_k, P_k)`` of either form, computed on the scaled data ``d``.

    ``L = A + B Kb`` is the predicted closed loop: ``F0 + G0 K`` for the closed form, plus the fictitious
    input's feedback ``v = Kb[m:] x`` for the block form (eq. (15)'s ``L``, which is not ``F0 + G0 K``).
    """
    m = model.m

    def step(P_next: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        Kb, L, Pt = _data_step(d, d.s * P_next)
        return L, Kb[:m] - d.K2, Pt / d.s

    return step


def _setup(model: PolytopicModel, weights: Weights, form: str, mu: float, beta: float):
    """Scaled Riccati data and the form's one-step map, built once per (model, weights, settings)."""
    d = _data(model, np.asarray(weights.Q), np.asarray(weights.R), form, mu, beta)
    return d, _scaled_step(d, model)


def riccati_map(model: PolytopicModel, weights: Weights, *, form: Form = "closed", mu: float,
                beta: float | None = None):
    """The one-step map ``P_{k+1} -> (L_k, K_k, P_k)`` of a form, for a time-invariant model.

    Parameters
    ----------
    model : PolytopicModel
    weights : Weights
        ``Q (n, n)`` and ``R (m, m)`` are used (``P0`` is not).
    form : {"closed", "block"}
    mu : float
        Lemma 3's ``mu`` or Theorem 1's ``mu_bar``, ``> 0``.
    beta : float, optional
        Block form only, ``> 1``.

    Returns
    -------
    callable
        ``step(P_next) -> (L (n, n), K (m, n), P (n, n))``, eqs. (15) or (17)-(19). The set-up (QR or block
        assembly) is done once here, so ``step`` is what the infinite-horizon iteration calls.
    """
    form = _check_form(form)
    mu, beta_f = _check_penalties(form, mu, beta)
    weights.check_sizes(model.n, model.m)
    return _setup(model, weights, form, mu, beta_f)[1]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """``||a - b||_F / ||b||_F`` (``b = 0`` counts as the smallest positive float)."""
    D = a - b
    d, e = D.ravel(), b.ravel()
    return math.sqrt(d.dot(d)) / max(math.sqrt(e.dot(e)), _TINY)


def _iterate_scaled(d: _Data, Pt: np.ndarray, tol: float, max_iter: int) -> tuple[np.ndarray, int, float]:
    """The recursion (15) or (19) in scaled form, lean: ~10 small products per step.

    Stops at the first step whose relative change ``||P_k - P_{k+1}||_F / ||P_k||_F`` is ``<= tol``;
    returns ``(P_tilde, iterations, change)``.
    """
    A, B, Q, R = d.A, d.B, d.Q, d.R
    At, Bt = A.T, B.T
    tol2 = tol * tol
    change2 = np.inf
    for it in range(1, max_iter + 1):
        PA = Pt.dot(A)
        BtPA = Bt.dot(PA)
        Kb = -_solve(R + Bt.dot(Pt.dot(B)), BtPA)
        Pn = Q + At.dot(PA) + BtPA.T.dot(Kb)
        Pn = _symmetrized(Pn)  # the skew part of this form is an unstable mode: remove it every step
        D = Pn - Pt
        Pt = Pn
        d, p = D.ravel(), Pn.ravel()
        change2 = float(d.dot(d)) / (float(p.dot(p)) + _TINY)
        if not change2 <= tol2:
            if not np.isfinite(change2):
                raise ConvergenceError(f"Riccati iteration diverged (non-finite P) at iteration {it}",
                                       iterations=it, residual=float("inf"))
            continue
        return Pt, it, float(np.sqrt(change2))
    raise ConvergenceError(f"Riccati iteration did not converge in {max_iter} iterations "
                           f"(relative change {np.sqrt(change2):.3g} > tol {tol:.3g})", iterations=max_iter,
                           residual=float(np.sqrt(change2)))


def _doubling(d: _Data, tol: float = 1e-13, max_iter: int = 64) -> np.ndarray:
    """Stabilizing DARE solution by the structure-preserving doubling algorithm (SDA).

    Chu, Fan and Lin, "A structure-preserving doubling algorithm for discrete-time algebraic Riccati
    equations", Linear Algebra Appl. 396 (2005): with ``A_0 = A``, ``G_0 = B R^-1 B^T``, ``H_0 = Q``,
    ``W = I + G_k H_k``, ``A_{k+1} = A_k W^-1 A_k``, ``G_{k+1} = G_k + A_k W^-1 G_k A_k^T``,
    ``H_{k+1} = H_k + A_k^T H_k W^-1 A_k``. ``H_k`` is the Riccati recursion after ``2^k`` steps from zero
    terminal cost, so it converges quadratically to the stabilizing solution.

    It stops when the relative change of ``H`` is at most ``tol``, or when the error left in ``H_{k+1}`` is
    bounded by ``tol``: the doubling's error is ``X - H_k = A_k^T X (I + G_k X)^-1 A_k``, at most
    ``||A_k||^2 ||X||`` (Chu, Fan and Lin, sec. 3; Lin and Xu, SIAM J. Matrix Anal. Appl. 28 (2006)), so
    ``sqrt(n) ||A_{k+1}||_F^2 <= tol / 2`` (:data:`ERROR_BOUND_SHARE`) leaves a relative Frobenius error of at
    most ``tol``. That saves the last step, whose change is below the rounding of ``H``, and unlike any
    extrapolation from the changes alone it cannot be fooled by a slow mode of small cost.
    """
    # Every operand of a product below is C- or F-contiguous (numpy copies any other view before calling
    # BLAS, and adds views of mixed layout slowly), the sums are done in place, and ``S[...] = X.T`` then
    # ``S += X`` is numpy's cheapest ``X + X^T`` on small arrays.
    n = d.A.shape[0]
    Ak = d.A
    Gk = d.B.dot(_solve(d.R, d.B.T))
    S = np.empty((n, n))
    S[...] = Gk.T
    Gk += S
    Gk *= 0.5
    Hk = np.empty((n, n))
    Hk[...] = d.Q.T
    Hk += d.Q
    Hk *= 0.5  # symmetric; each increment D is symmetric but for rounding, so H_k is symmetrized at the end
    Hr = Hk.reshape(-1)  # a view: H_k raveled, updated with it
    AG = np.empty((n, 2 * n))  # [A_k, G_k], the right-hand side of each step's solve
    eye = _eye(n)
    tol2 = tol * tol
    bound = float(Hr.dot(Hr))  # at least ||H_k||_F^2
    a_stop = ERROR_BOUND_SHARE * tol / math.sqrt(n)  # ||A_{k+1}||_F^2 at most this: H_{k+1} is within tol
    gesv, isfinite = _gesv, math.isfinite
    for _ in range(max_iter):
        W = Gk.dot(Hk)
        W += eye
        AG[:, :n] = Ak
        AG[:, n:] = Gk
        X, info = gesv(W, AG)[2:]              # [V1, V2] = W^-1 [A_k, G_k], F-contiguous halves
        if info:
            X = np.linalg.solve(W, AG)         # numpy's outcome for a singular or non-finite W
        V1 = X[:, :n]
        AkT = Ak.T
        D = AkT.dot(Hk.dot(V1))                # H_{k+1} - H_k = A_k^T H_k V1 (symmetric but for rounding)
        Hk += D
        Dr = D.reshape(-1)
        num = Dr.dot(Dr)
        if not isfinite(num):
            break
        # ||H_{k+1}|| <= ||H_k|| + ||D||: the norm itself is worked out only once the change could pass the
        # test against that bound
        bound = (math.sqrt(bound) + math.sqrt(num)) ** 2
        A_next = Ak.dot(V1)                    # A_{k+1} = A_k V1
        Ar = A_next.reshape(-1)
        within = Ar.dot(Ar) <= a_stop          # the error bound: H_{k+1} is within tol
        if within or num <= tol2 * bound:
            bound = Hr.dot(Hr)
            if not isfinite(bound):
                break
            if within or num <= tol2 * bound:
                S[...] = Hk.T                  # (G_{k+1} is not needed)
                S += Hk
                S *= 0.5
                return S
        Gk += Ak.dot(X[:, n:]).dot(AkT)        # G_{k+1} = G_k + A_k V2 A_k^T
        Ak = A_next
    raise ConvergenceError("the doubling iteration for the DARE of Theorem 2 did not converge "
                           "(no stabilizing solution?)", iterations=max_iter, residual=float("inf"))


def design(model: PolytopicModel, weights: Weights, *, form: Form = "closed", mu: float,
           beta: float | None = None, method: Method = "iterate", tol: float = 1e-12,
           max_iter: int = 100_000) -> RegulatorResult:
    """Infinite-horizon robust regulator: the converged gain of Lemma 3 or Theorem 1.

    Parameters
    ----------
    model : PolytopicModel
        Time-invariant polytopic model (eqs. (1)-(3)).
    weights : Weights
        ``Q``, ``R`` and the initial ``P0`` of the recursion (the terminal weight ``P_N``).
    form : {"closed", "block"}
        Theorem 1 (``mu`` is ``mu_bar``) or Lemma 3 (``mu`` and ``beta > 1``).
    mu : float
        Penalty parameter, ``> 0``.
    beta : float, optional
        Block form only, ``> 1`` (the paper's Table 1 uses 1.2).
    method : {"iterate", "dare", "doubling"}
        ``"iterate"`` runs the recursion (15) or (19) from ``P0`` until the relative change of ``P`` is below
        ``tol`` (the paper's procedure). ``"dare"`` solves the algebraic Riccati equation of Theorem 2 with
        :func:`scipy.linalg.solve_discrete_are` (generalized Schur method). ``"doubling"`` solves the same
        equation by the structure-preserving doubling algorithm (quadratic convergence, the fastest for
        small n). With ``"dare"`` and ``"doubling"``, ``P0`` is irrelevant.
    tol : float
        Relative convergence tolerance on ``P`` for ``"iterate"``.
    max_iter : int
        Iteration limit for ``"iterate"``.

    Returns
    -------
    RegulatorResult
        ``K`` and ``L`` come from one final step of the form's own map at the converged ``P``, and
        ``residual`` is the relative change that step makes: every method is checked the same way.

    Raises
    ------
    ValueError
        Bad form, method, penalties or weight shapes.
    ConvergenceError
        The iteration reached ``max_iter``, or diverged, or the DARE has no stabilizing solution.

    Examples
    --------
    >>> from rrlqr import examples, design
    >>> ex = examples.paper1()
    >>> r = design(ex.model, ex.weights, form="closed", mu=1e10)
    >>> r.K.shape
    (1, 4)
    """
    form = _check_form(form)
    if method not in _METHODS:
        raise ValueError(f"method must be one of {', '.join(_METHODS)}, got {method!r}")
    mu, beta_f = _check_penalties(form, mu, beta)
    weights.check_sizes(model.n, model.m)
    tol = as_positive_scalar("tol", tol)
    if isinstance(max_iter, bool) or int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"max_iter must be an integer >= 1, got {max_iter!r}")
    max_iter = int(max_iter)
    d = _data(model, np.asarray(weights.Q), np.asarray(weights.R), form, mu, beta_f)
    iterations = 0
    with np.errstate(over="ignore", invalid="ignore"):  # divergence is detected, not warned about
        if method == "iterate":
            Pt, iterations, _ = _iterate_scaled(d, d.s * np.asarray(weights.P0), tol, max_iter)
        elif method == "doubling":
            Pt = _doubling(d)
        else:
            try:
                Pt = sla.solve_discrete_are(d.A, d.B, d.Q, d.R)
            except (np.linalg.LinAlgError, ValueError) as exc:
                raise ConvergenceError(f"the DARE of Theorem 2 has no stabilizing solution: {exc}",
                                       iterations=0, residual=float("inf")) from None
            Pt = _symmetrized(Pt)
        # the form's own map at the converged P, on the scaled data like every step (the relative residual
        # does not depend on the scale)
        Kb, L, Pt1 = _data_step(d, Pt)
    residual = _rel(Pt1, Pt)
    if not math.isfinite(residual):
        raise ConvergenceError("the Riccati solution is not finite", iterations=iterations, residual=residual)
    K, P = Kb[:model.m] - d.K2, Pt / d.s
    return RegulatorResult(K, P, L, iterations, residual, form, method, mu, beta_f)


def finite_horizon(model: PolytopicModel | TimeVaryingModel, weights: Weights, *, horizon: int | None = None,
                   form: Form = "closed", mu: float, beta: float | None = None) -> HorizonResult:
    """Finite-horizon recursion ``k = N-1, ..., 0`` of Lemma 3 or Theorem 1, eq. (14)/(16).

    Parameters
    ----------
    model : PolytopicModel or TimeVaryingModel
        One model for every step (then ``horizon`` is required) or one per step.
    weights : Weights
        ``Q``, ``R`` (every step) and the terminal ``P0`` (= ``P_N``).
    horizon : int, optional
        N, for a time-invariant ``model``; must match ``model.horizon`` if given with a time-varying one.
    form, mu, beta
        As in :func:`design`.

    Returns
    -------
    HorizonResult
        ``K[k]`` is the gain at step k (``u_k = K[k] x_k``).
    """
    if isinstance(model, PolytopicModel):
        if horizon is None:
            raise ValueError("horizon is required with a time-invariant model")
        tv = TimeVaryingModel.constant(model, horizon)
    elif isinstance(model, TimeVaryingModel):
        tv = model
        if horizon is not None and int(horizon) != tv.horizon:
            raise ValueError(f"horizon={horizon} does not match the time-varying model's {tv.horizon} steps")
    else:
        raise ValueError("model must be a PolytopicModel or a TimeVaryingModel")
    form = _check_form(form)
    mu, beta_f = _check_penalties(form, mu, beta)
    m0 = tv[0]
    weights.check_sizes(m0.n, m0.m)
    N, n, m = tv.horizon, m0.n, m0.m
    Ks, Ls, Ps = np.empty((N, m, n)), np.empty((N, n, n)), np.empty((N + 1, n, n))
    Ps[N] = weights.P0
    maps: dict[int, Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    for k in range(N - 1, -1, -1):
        mk = tv[k]
        if id(mk) not in maps:  # a model repeated over steps is set up once
            maps[id(mk)] = _setup(mk, weights, form, mu, beta_f)[1]
        Ls[k], Ks[k], Ps[k] = maps[id(mk)](Ps[k + 1])
    return HorizonResult(Ks, Ls, Ps, form, mu, beta_f)


def nominal_lqr(model: PolytopicModel, weights: Weights) -> np.ndarray:
    """LQR gain of the nominal model ``(F0, G0)`` (vertices ignored), ``u = K x``, shape ``(m, n)``.

    ``K = -(R + G0^T P G0)^-1 G0^T P F0`` with ``P`` the stabilizing solution of the DARE on
    ``(F0, G0, Q, R)`` (:func:`scipy.linalg.solve_discrete_are`); ``weights.P0`` is not used.

    Raises
    ------
    ConvergenceError
        The DARE has no stabilizing solution (e.g. ``(F0, G0)`` not stabilizable).
    """
    weights.check_sizes(model.n, model.m)
    F0, G0, R = model.F0, model.G0, np.asarray(weights.R)
    try:
        P = sla.solve_discrete_are(F0, G0, np.asarray(weights.Q), R)
        K = -np.linalg.solve(R + G0.T @ P @ G0, G0.T @ P @ F0)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ConvergenceError(f"the nominal DARE has no stabilizing solution: {exc}", iterations=0,
                               residual=float("inf")) from None
    if not np.all(np.isfinite(K)):
        raise ConvergenceError("the nominal DARE returned non-finite values", iterations=0,
                               residual=float("inf"))
    return K
