"""Many infinite-horizon designs at once: the gains of Theorem 1 or Lemma 3, vectorised over a batch.

:func:`design_many` computes, for every member of a batch of models, weights and penalties, the gain that
:func:`rrlqr.design` computes one at a time, by the same steps on stacked ``(B, ...)`` arrays:

1. the square-root set-up of :mod:`rrlqr._riccati` (one QR factorization per member of the stacked
   ``[sqrt(w) G_hat_V, sqrt(w) F_hat_V; sqrt(s) R^1/2, 0]``, ``s = 1 / mu``; ``w = 1`` for the closed form,
   ``beta`` for the block form), done by :func:`numpy.linalg.qr` on the whole stack;
2. the scaled Riccati equation of Theorem 2 solved by the structure-preserving doubling (``"doubling"``) or
   the recursion (15)/(19) from ``P0`` (``"iterate"``), each step one batched :func:`numpy.linalg.solve`
   and a few batched products for every member still running. Each member stops at the step where the
   single design would stop (its own convergence test), and a member that stops, converged or not, leaves
   the working set, so the others carry on alone;
3. one more step of the form's own map at the converged ``P``, batched, which gives ``K`` and ``L`` and the
   relative change ``||T(P) - P||_F / ||P||_F`` that :func:`rrlqr.design` reports as ``residual``.

The members are independent, so a large batch is computed 1024 members at a time (stacks that stay in the
processor's cache are faster than one stack of every member).

A member fails, and is reported as failed with the reason (:attr:`BatchResult.errors`), when its
iteration diverges or does not converge within the limit, when a solve meets an exactly singular matrix,
when its solution is not finite, or when its residual exceeds ``residual_tol``; its ``K``, ``P`` and ``L``
are NaN, so a failed member's gain cannot be used by mistake.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ._model import PolytopicModel, Weights, check_same_shape
from ._riccati import ERROR_BOUND_SHARE, ConvergenceError, Form, RegulatorResult, _check_form, _hat
from ._validation import as_positive_scalar, read_only

__all__ = ["BatchConvergenceError", "BatchMethod", "BatchResult", "design_many"]

BatchMethod = Literal["doubling", "iterate"]
_BATCH_METHODS = ("doubling", "iterate")
_TINY = np.finfo(float).tiny

# Doubling settings of rrlqr.design(method="doubling") (rrlqr._riccati._doubling): the same here, so that
# every member stops where the single design stops.
_DOUBLING_TOL = 1e-13
_DOUBLING_STEPS = 64
#: Default largest relative Riccati residual of a member (design_many's residual_tol).
_RESIDUAL_TOL = 1e-8
#: Members computed together: (1024, 8, 16) stacks stay in cache, larger batches run chunk by chunk.
_CHUNK = 1024


class BatchConvergenceError(ConvergenceError):
    """Members of a batch failed (``design_many(..., on_failure="raise")``).

    Attributes
    ----------
    failures : dict of int to str
        The index of every failed member and why it failed.
    iterations, residual
        Those of the first failed member (as :class:`ConvergenceError` reports them).
    """

    def __init__(self, message: str, *, failures: dict[int, str], iterations: int, residual: float) -> None:
        super().__init__(message, iterations=iterations, residual=residual)
        self.failures = failures


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Many infinite-horizon designs, member ``i`` being what ``design(...)`` returns for its settings.

    Attributes
    ----------
    K : (B, m, n) ndarray
        Feedback gains, ``u_k = K[i] x_k``; NaN for a failed member.
    P : (B, n, n) ndarray
        Converged cost matrices (unscaled: the paper's ``P``); NaN for a failed member.
    L : (B, n, n) ndarray
        The predicted closed loops of eq. (14)/(17); NaN for a failed member.
    iterations : (B,) ndarray of int
        Riccati iterations performed (``"iterate"``; 0 for ``"doubling"``, as :func:`rrlqr.design`
        reports), or where a failed iteration stopped.
    residual : (B,) ndarray
        Relative fixed-point residual ``||T(P) - P||_F / ||P||_F`` of the form's one-step map ``T``
        (``inf`` when no finite solution was found).
    ok : (B,) ndarray of bool
        Converged, finite and with ``residual <= residual_tol``.
    errors : tuple of str
        Why each member failed (``""`` for the members that did not).
    form, method : str
        The form (``"closed"`` or ``"block"``) and the solver (``"doubling"`` or ``"iterate"``).
    mu : (B,) ndarray
        Each member's penalty (Lemma 3's ``mu`` or Theorem 1's ``mu_bar``).
    beta : (B,) ndarray
        Each member's ``beta`` (``nan`` for the closed form).
    residual_tol : float
        The largest residual accepted.
    """

    K: np.ndarray
    P: np.ndarray
    L: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    ok: np.ndarray
    errors: tuple[str, ...]
    form: str
    method: str
    mu: np.ndarray
    beta: np.ndarray
    residual_tol: float

    def __len__(self) -> int:
        return len(self.ok)

    def __getitem__(self, i: int) -> RegulatorResult:
        """Member ``i`` as a :class:`~rrlqr.RegulatorResult`; :class:`~rrlqr.ConvergenceError` if it failed.

        Negative indices count from the end; ``IndexError`` past it.
        """
        i = range(len(self))[i]
        iterations, residual = int(self.iterations[i]), float(self.residual[i])
        if not self.ok[i]:
            raise ConvergenceError(f"member {i}: {self.errors[i]}", iterations=iterations, residual=residual)
        return RegulatorResult(self.K[i], self.P[i], self.L[i], iterations, residual, self.form, self.method,
                               float(self.mu[i]), float(self.beta[i]))

    @property
    def failed(self) -> np.ndarray:
        """Indices of the failed members, ``(F,)`` int (empty when every member converged)."""
        return np.flatnonzero(~self.ok)

    def raise_failures(self) -> None:
        """Raise :class:`BatchConvergenceError` naming every failed member; return if none failed."""
        bad = self.failed
        if not len(bad):
            return
        failures = {int(i): self.errors[i] for i in bad}
        shown = "; ".join(f"member {i} (mu {self.mu[i]:.6g}): {why}" for i, why in list(failures.items())[:5])
        more = f"; and {len(bad) - 5} more" if len(bad) > 5 else ""
        i0 = int(bad[0])
        raise BatchConvergenceError(f"{len(bad)} of {len(self)} designs failed: {shown}{more}",
                                    failures=failures, iterations=int(self.iterations[i0]),
                                    residual=float(self.residual[i0]))


# ---------------------------------------------------------------------------------------------------------
# Validation: one clear ValueError per bad argument, naming the member.
# ---------------------------------------------------------------------------------------------------------
def _one_or_many(value: Any, kind: type, name: str) -> list[Any]:
    """``[value]`` for one ``kind``, else the non-empty sequence as a list (its items are checked by the
    caller); ``ValueError`` naming ``name`` otherwise."""
    if isinstance(value, kind):
        return [value]
    if isinstance(value, str | bytes) or not isinstance(value, Sequence):
        raise ValueError(f"{name} must be a {kind.__name__} or a sequence of them, got "
                         f"{type(value).__name__}")
    items = list(value)
    if not items:
        raise ValueError(f"{name} must hold at least one {kind.__name__}, got an empty sequence")
    return items


def _models(model: Any) -> list[PolytopicModel]:
    models = _one_or_many(model, PolytopicModel, "model")
    check_same_shape(models, "model")
    return models


def _weights(weights: Any, n: int, m: int) -> list[Weights]:
    items = _one_or_many(weights, Weights, "weights")
    for i, w in enumerate(items):
        if not isinstance(w, Weights):
            raise ValueError(f"weights[{i}] must be a Weights, got {type(w).__name__}")
        try:
            w.check_sizes(n, m)
        except ValueError as exc:
            raise ValueError(f"weights[{i}]: {exc}" if len(items) > 1 else str(exc)) from None
    return items


def _values(name: str, value: Any, *, greater_than: float) -> np.ndarray:
    """A number or a 1-D sequence of numbers, each finite and ``> greater_than``, as a float array."""
    message = f"{name} must be a number or a 1-D sequence of numbers > {greater_than:g}"
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):  # ragged nesting
        raise ValueError(f"{message}, got {value!r}") from None
    if raw.ndim == 0:
        return np.array([as_positive_scalar(name, value, greater_than=greater_than)])
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{message}, got {value!r}") from None
    if raw.dtype == bool or raw.dtype.kind in "OSUV":
        raise ValueError(f"{message}, got an array of {raw.dtype}")
    if a.ndim != 1:
        raise ValueError(f"{message}, got shape {a.shape}")
    if not len(a):
        raise ValueError(f"{name} must hold at least one value, got an empty sequence")
    bad = np.flatnonzero(~(np.isfinite(a) & (a > greater_than)))
    if len(bad):
        i = int(bad[0])
        raise ValueError(f"{name}[{i}] must be a finite number > {greater_than:g}, got {float(a[i])!r}")
    return a


def _batch_size(**lengths: int) -> int:
    sizes = {k: v for k, v in lengths.items() if v != 1}
    if len(set(sizes.values())) > 1:
        listed = ", ".join(f"{k} {v}" for k, v in sizes.items())
        raise ValueError(f"the batch sizes differ ({listed}): give model, weights, mu and beta either once "
                         "for every member or once per member")
    return next(iter(sizes.values()), 1)


# ---------------------------------------------------------------------------------------------------------
# The batched computation. Arrays carry the batch first: (B, ...) or (1, ...) when shared by every member.
# ---------------------------------------------------------------------------------------------------------
def _T(a: np.ndarray) -> np.ndarray:
    return np.swapaxes(a, -1, -2)


def _sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + _T(a))


def _solve(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Batched ``a^-1 b``; with an exactly singular member, member by member: ``(x, singular mask)``.

    ``numpy.linalg.solve`` refuses the whole stack when one matrix has a zero pivot; then each member is
    solved alone and the singular ones get NaN (and are reported by the caller).
    """
    try:
        return np.linalg.solve(a, b), None
    except np.linalg.LinAlgError:
        batch = np.broadcast_shapes(a.shape[:-2], b.shape[:-2])
        a, b = np.broadcast_to(a, batch + a.shape[-2:]), np.broadcast_to(b, batch + b.shape[-2:])
        x = np.full(b.shape, np.nan)
        singular = np.zeros(len(a), dtype=bool)
        for i in range(len(a)):
            try:
                x[i] = np.linalg.solve(a[i], b[i])
            except np.linalg.LinAlgError:
                singular[i] = True
        return x, singular


def _scaled_data(F0: np.ndarray, G0: np.ndarray, Fv: np.ndarray, Gv: np.ndarray, Q: np.ndarray,
                 R: np.ndarray, form: str, mu: np.ndarray, beta: np.ndarray):
    """The scaled Riccati data of :func:`rrlqr._riccati._closed_data` / ``_block_data``, batched.

    ``F0 (B|1, n, n)``, ``G0 (B|1, n, m)``, ``Fv (B|1, nV, n)``, ``Gv (B|1, nV, m)``, ``Q (B|1, n, n)``,
    ``R (B|1, m, m)``, ``mu (B,)``, ``beta (B,)``. Returns ``A (B, n, n)``, ``Bm (B|1, n, p)``,
    ``Qt (B, n, n)``, ``Rd (B, p, p)``, ``K2 (B, m, n)``, ``s (B,)``; ``p = m`` (closed) or ``m + n``.
    """
    B, n, m, rows = len(mu), F0.shape[-1], G0.shape[-1], Fv.shape[-2]
    s = 1.0 / mu
    U = _T(np.linalg.cholesky(R))  # R = U^T U
    stacked = np.zeros((B, rows + m, m + n))
    if form == "closed":
        stacked[:, :rows, :m] = Gv
        stacked[:, :rows, m:] = Fv
    else:
        sw = np.sqrt(beta)[:, None, None]
        stacked[:, :rows, :m] = sw * Gv
        stacked[:, :rows, m:] = sw * Fv
    stacked[:, rows:, :m] = np.sqrt(s)[:, None, None] * U
    T = np.linalg.qr(stacked, mode="r")  # (B, m + n, m + n): LAPACK's dgeqrf on every member
    T11, T12, T22 = T[:, :m, :m], T[:, :m, m:], T[:, m:, m:]
    K2 = np.linalg.solve(T11, T12)  # T11 is triangular: no pivoting, i.e. back substitution
    Rt = _T(T11) @ T11
    Qt = s[:, None, None] * Q + _T(T22) @ T22
    A = F0 - G0 @ K2
    if form == "closed":
        return A, G0, Qt, Rt, K2, s
    c = beta * (rows // n) / (beta - 1.0)  # V = rows / n
    Bm = np.zeros((G0.shape[0], n, m + n))
    Bm[:, :, :m] = G0
    Bm[:, :, m:] = np.eye(n)
    Rd = np.zeros((B, m + n, m + n))
    Rd[:, :m, :m] = Rt
    Rd[:, m:, m:] = c[:, None, None] * np.eye(n)
    return A, Bm, Qt, Rd, K2, s


# status codes of a member's solve
_CONVERGED, _NOT_CONVERGED, _DIVERGED, _SINGULAR = 0, 1, 2, 3


def _doubling(A: np.ndarray, Bm: np.ndarray, Qd: np.ndarray, Rd: np.ndarray, tol: float, max_iter: int):
    """The doubling of :func:`rrlqr._riccati._doubling` for every member, with its stopping rule.

    Returns ``H (B, n, n)`` (NaN where not converged), ``status (B,)`` and ``steps (B,)`` (the doubling
    step where each member stopped).
    """
    B, n = A.shape[0], A.shape[-1]
    H_out = np.full((B, n, n), np.nan)
    status = np.full(B, _NOT_CONVERGED)
    steps = np.full(B, max_iter)
    Gb, singular = _solve(Rd, _T(Bm))
    AG = np.empty((B, n, 2 * n))  # [A_k, G_k]: the right-hand side of each step's solve, updated in place
    AG[..., :n] = A
    AG[..., n:] = _sym(Bm @ Gb)
    Hk = _sym(Qd)
    idx = np.arange(B)
    if singular is not None:  # pragma: no cover - R_tilde is positive definite
        status[singular] = _SINGULAR
        steps[singular] = 0
        keep = ~singular
        idx, AG, Hk = idx[keep], AG[keep], Hk[keep]
    eye = np.eye(n)
    tol2 = tol * tol
    a_stop = ERROR_BOUND_SHARE * tol / np.sqrt(n)  # the error bound of rrlqr._riccati._doubling
    for k in range(1, max_iter + 1):
        if not len(idx):
            break
        W = AG[..., n:] @ Hk
        W += eye
        X, singular = _solve(W, AG)
        D = _T(AG[..., :n]) @ (Hk @ X[..., :n])  # H_{k+1} - H_k = A_k^T H_k V1
        Hk += _sym(D)
        num = np.einsum("bij,bij->b", D, D)
        den = np.einsum("bij,bij->b", Hk, Hk)
        finite = np.isfinite(num + den)
        A_next = AG[..., :n] @ X[..., :n]    # A_{k+1} = A_k V1
        done = finite & ((num <= tol2 * den) | (np.einsum("bij,bij->b", A_next, A_next) <= a_stop))
        stop = done | ~finite
        if stop.any():
            H_out[idx[done]] = Hk[done]
            status[idx[done]] = _CONVERGED
            status[idx[~finite]] = _DIVERGED
            if singular is not None:
                status[idx[singular]] = _SINGULAR
            steps[idx[stop]] = k
            keep = ~stop
            idx, AG, Hk, X, A_next = idx[keep], AG[keep], Hk[keep], X[keep], A_next[keep]
        Ak, Gk = AG[..., :n], AG[..., n:]    # the members still running:
        AkT = _T(Ak)
        Gk += (Ak @ X[..., n:]) @ AkT        # G_{k+1} = G_k + A_k V2 A_k^T
        Ak[...] = A_next
    return H_out, status, steps


def _take(a: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Rows ``keep`` of a per-member array; a shared ``(1, ...)`` array is left as it is."""
    return a if a.shape[0] == 1 else a[keep]


def _iterate(A: np.ndarray, Bm: np.ndarray, Qd: np.ndarray, Rd: np.ndarray, Pt0: np.ndarray, tol: float,
             max_iter: int):
    """The recursion of :func:`rrlqr._riccati._iterate_scaled` for every member, with its stopping rule.

    Returns ``P_tilde (B, n, n)`` (NaN where not converged), ``status (B,)``, ``iterations (B,)`` and the
    last relative change ``(B,)``.
    """
    B, n = A.shape[0], A.shape[-1]
    P_out = np.full((B, n, n), np.nan)
    status = np.full(B, _NOT_CONVERGED)
    iters = np.full(B, max_iter)
    change = np.full(B, np.inf)
    idx = np.arange(B)
    Pt = np.array(np.broadcast_to(Pt0, (B, n, n)))
    Bt = _T(Bm)
    tol2 = tol * tol
    for it in range(1, max_iter + 1):
        if not len(idx):
            break
        At = _T(A)
        PA = Pt @ A
        BtPA = Bt @ PA
        Kb, singular = _solve(Rd + Bt @ (Pt @ Bm), BtPA)
        Pn = Qd + At @ PA - _T(BtPA) @ Kb
        Pn = _sym(Pn)
        Dm = Pn - Pt
        Pt = Pn
        change2 = np.einsum("bij,bij->b", Dm, Dm) / (np.einsum("bij,bij->b", Pn, Pn) + _TINY)
        change[idx] = np.sqrt(change2)
        finite = np.isfinite(change2)
        done = change2 <= tol2
        stop = done | ~finite
        if stop.any():
            P_out[idx[done]] = Pt[done]
            status[idx[done]] = _CONVERGED
            status[idx[~finite]] = _DIVERGED
            if singular is not None:  # pragma: no cover - R_tilde + B^T P B is positive definite
                status[idx[singular]] = _SINGULAR
            iters[idx[stop]] = it
            keep = ~stop
            idx, Pt = idx[keep], Pt[keep]
            A, Bm, Bt, Qd, Rd = (_take(x, keep) for x in (A, Bm, Bt, Qd, Rd))
    return P_out, status, iters, change


def _final_step(A: np.ndarray, Bm: np.ndarray, Qd: np.ndarray, Rd: np.ndarray, K2: np.ndarray,
                Pt: np.ndarray, m: int):
    """One step of the form's map at the scaled ``P_tilde = s P``, batched: ``L, K`` and the relative
    residual (which does not depend on the scale)."""
    BtP = _T(Bm) @ Pt
    Kb, _ = _solve(Rd + BtP @ Bm, BtP @ A)
    Kb = -Kb
    Acl = A + Bm @ Kb
    Pn = Qd + _T(Kb) @ (Rd @ Kb) + _T(Acl) @ (Pt @ Acl)
    D = _sym(Pn) - Pt
    num = np.sqrt(np.einsum("bij,bij->b", D, D))
    den = np.maximum(np.sqrt(np.einsum("bij,bij->b", Pt, Pt)), _TINY)
    return Acl, Kb[:, :m] - K2, num / den


def _design_arrays(F0: np.ndarray, G0: np.ndarray, Fv: np.ndarray, Gv: np.ndarray, Q: np.ndarray,
                   R: np.ndarray, P0: np.ndarray | None, form: str, mu: np.ndarray, beta: np.ndarray,
                   method: str, tol: float, max_iter: int, residual_tol: float):
    """The whole batch on validated stacks (shapes as :func:`_scaled_data`; ``P0 (B|1, n, n)``).

    Returns ``K (B, m, n)``, ``P``, ``L (B, n, n)``, ``iterations (B,)``, ``residual (B,)``, ``ok (B,)``
    and the reasons ``errors`` (list of str).
    """
    B, m = len(mu), G0.shape[-1]
    with np.errstate(all="ignore"):  # divergence is detected per member, not warned about
        A, Bm, Qd, Rd, K2, s = _scaled_data(F0, G0, Fv, Gv, Q, R, form, mu, beta)
        if method == "doubling":
            Pt, status, steps = _doubling(A, Bm, Qd, Rd, _DOUBLING_TOL, _DOUBLING_STEPS)
            iterations = np.zeros(B, dtype=int)
            change = None
        else:
            Pt, status, steps, change = _iterate(A, Bm, Qd, Rd, s[:, None, None] * P0, tol, max_iter)
            iterations = steps
        P = Pt / s[:, None, None]
        # L = A + B Kb, as design() reports it (for the block form it includes the fictitious input)
        L, K, residual = _final_step(A, Bm, Qd, Rd, K2, Pt, m)
    residual = np.where(status == _CONVERGED, residual, np.inf)
    finite = np.isfinite(residual) & np.isfinite(K).all(axis=(1, 2)) & np.isfinite(L).all(axis=(1, 2))
    ok = finite & (residual <= residual_tol)
    errors = []
    for i in range(B):
        if ok[i]:
            errors.append("")
        elif status[i] == _SINGULAR:
            what = "doubling step" if method == "doubling" else "iteration"
            errors.append(f"a singular matrix at {what} {steps[i]} (no stabilizing solution?)")
        elif status[i] == _DIVERGED:
            errors.append(f"the doubling iteration for the DARE of Theorem 2 diverged (non-finite) at step "
                          f"{steps[i]} (no stabilizing solution?)" if method == "doubling" else
                          f"Riccati iteration diverged (non-finite P) at iteration {steps[i]}")
        elif status[i] == _NOT_CONVERGED:
            errors.append(f"the doubling iteration for the DARE of Theorem 2 did not converge in {steps[i]} "
                          "steps (no stabilizing solution?)" if method == "doubling" else
                          f"Riccati iteration did not converge in {max_iter} iterations (relative change "
                          f"{change[i]:.3g} > tol {tol:.3g})")
        elif not finite[i]:
            errors.append("the Riccati solution is not finite")
        else:
            errors.append(f"Riccati residual {residual[i]:.3g} above residual_tol {residual_tol:.3g}")
    bad = ~ok
    K[bad], P[bad], L[bad] = np.nan, np.nan, np.nan
    return K, P, L, iterations, residual, ok, errors


def design_many(model: PolytopicModel | Sequence[PolytopicModel], weights: Weights | Sequence[Weights], *,
                mu: float | Sequence[float] | np.ndarray, form: Form = "closed",
                beta: float | Sequence[float] | np.ndarray | None = None, method: BatchMethod = "doubling",
                tol: float = 1e-12, max_iter: int = 100_000, residual_tol: float = _RESIDUAL_TOL,
                on_failure: Literal["report", "raise"] = "report") -> BatchResult:
    """Many infinite-horizon designs at once: member ``i`` is ``design(model_i, weights_i, mu=mu_i, ...)``.

    The batch is given by ``model``, ``weights``, ``mu`` and ``beta``: each is one value shared by every
    member or a sequence with one value per member (all sequences of the same length ``B``). The designs
    are computed together with numpy on stacked ``(B, ...)`` arrays (module notes of ``rrlqr._batch``);
    each gain equals the one :func:`rrlqr.design` returns with the same settings, to rounding.

    Parameters
    ----------
    model : PolytopicModel or sequence of PolytopicModel
        Time-invariant polytopic model(s), eqs. (1)-(3); several must share ``n``, ``m`` and ``V``.
    weights : Weights or sequence of Weights
        ``Q (n, n)``, ``R (m, m)`` and, for ``"iterate"``, the initial ``P0 (n, n)``.
    mu : float or (B,) array_like
        Penalty, ``> 0``: Theorem 1's ``mu_bar`` (closed form) or Lemma 3's ``mu`` (block form).
    form : {"closed", "block"}
        Theorem 1 or Lemma 3.
    beta : float or (B,) array_like, optional
        Block form only, each ``> 1`` (the paper's Table 1 uses 1.2); ignored by the closed form.
    method : {"doubling", "iterate"}
        The structure-preserving doubling for the DARE of Theorem 2 (the same as ``design(...,
        method="doubling")``: quadratic convergence, ``P0`` irrelevant), or the recursion (15)/(19) from
        ``P0`` until the relative change of ``P`` is ``<= tol`` (``design``'s default, ``"iterate"``).
        SciPy's DARE solver (``design(..., method="dare")``) is not batched.
    tol : float
        Relative convergence tolerance on ``P`` for ``"iterate"`` (as in :func:`rrlqr.design`).
    max_iter : int
        Iteration limit for ``"iterate"`` (as in :func:`rrlqr.design`).
    residual_tol : float
        Largest relative residual ``||T(P) - P||_F / ||P||_F`` (dimensionless) a member may have; a member
        above it is reported as failed. :func:`rrlqr.design` computes the same residual.
    on_failure : {"report", "raise"}
        ``"report"``: failed members are marked in the result (``ok``, ``errors``; their matrices NaN).
        ``"raise"``: a :class:`BatchConvergenceError` naming them, once the whole batch is done.

    Returns
    -------
    BatchResult
        ``K (B, m, n)``, ``P (B, n, n)``, ``L (B, n, n)``, ``iterations (B,)``, ``residual (B,)``,
        ``ok (B,)``, ``errors`` (B strings); ``result[i]`` is member ``i`` as a
        :class:`~rrlqr.RegulatorResult`. Units are the model's: ``K[i]`` maps the state's units to the
        input's (``u = K[i] x``), ``P[i]`` is in the cost's units per squared state unit.

    Raises
    ------
    ValueError
        Bad form, method or settings; weights not matching the model; batch sizes that differ; a
        non-positive ``mu`` or a ``beta <= 1`` (the message names the member).
    BatchConvergenceError
        With ``on_failure="raise"``, when any member failed.

    Examples
    --------
    >>> import numpy as np
    >>> from rrlqr import design, design_many, examples
    >>> ex = examples.paper1()
    >>> r = design_many(ex.model, ex.weights, mu=np.geomspace(1.0, 1e15, 16))
    >>> r.K.shape, bool(r.ok.all())
    ((16, 1, 4), True)
    >>> one = design(ex.model, ex.weights, mu=1e15, method="doubling")
    >>> bool(np.allclose(r.K[-1], one.K, rtol=1e-10, atol=0))
    True
    """
    form = _check_form(form)
    if method not in _BATCH_METHODS:
        extra = " (scipy's DARE solver is not batched: use rrlqr.design)" if method == "dare" else ""
        raise ValueError(f"method must be one of {', '.join(_BATCH_METHODS)}, got {method!r}{extra}")
    if on_failure not in ("report", "raise"):
        raise ValueError(f"on_failure must be one of report, raise, got {on_failure!r}")
    tol = as_positive_scalar("tol", tol)
    if isinstance(max_iter, bool) or int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"max_iter must be an integer >= 1, got {max_iter!r}")
    max_iter = int(max_iter)
    residual_tol = as_positive_scalar("residual_tol", residual_tol)
    models = _models(model)
    n, m = models[0].n, models[0].m
    ws = _weights(weights, n, m)
    mus = _values("mu", mu, greater_than=0.0)
    if form == "block":
        if beta is None:
            raise ValueError("beta is required for the block form (beta > 1)")
        betas = _values("beta", beta, greater_than=1.0)
    else:
        betas = np.array([np.nan])
    B = _batch_size(model=len(models), weights=len(ws), mu=len(mus), beta=len(betas))
    F0 = np.stack([mk.F0 for mk in models])
    G0 = np.stack([mk.G0 for mk in models])
    hats = [_hat(mk) for mk in models]
    Fv = np.stack([h[0] for h in hats])
    Gv = np.stack([h[1] for h in hats])
    Q = np.stack([w.Q for w in ws])
    R = np.stack([w.R for w in ws])
    P0 = np.stack([w.P0 for w in ws]) if method == "iterate" else None
    mu_b = np.broadcast_to(mus, (B,)).copy()
    beta_b = np.broadcast_to(betas, (B,)).copy()
    parts = []
    for lo in range(0, B, _CHUNK):  # chunks that stay in cache; the members are independent
        hi = min(lo + _CHUNK, B)

        def rows(a: np.ndarray, lo: int = lo, hi: int = hi) -> np.ndarray:
            return a if a.shape[0] == 1 else a[lo:hi]

        parts.append(_design_arrays(rows(F0), rows(G0), rows(Fv), rows(Gv), rows(Q), rows(R),
                                    None if P0 is None else rows(P0), form, mu_b[lo:hi], beta_b[lo:hi],
                                    method, tol, max_iter, residual_tol))
    K, P, L, iterations, residual, ok = (np.concatenate([part[j] for part in parts]) for j in range(6))
    errors = tuple(e for part in parts for e in part[6])
    result = BatchResult(*(read_only(a) for a in (K, P, L, iterations, residual, ok)), errors, form, method,
                         read_only(mu_b), read_only(beta_b), residual_tol)
    if on_failure == "raise":
        result.raise_failures()
    return result


def _lqr_many(F0: np.ndarray, G0: np.ndarray, Q: np.ndarray, R: np.ndarray,
              residual_tol: float = _RESIDUAL_TOL) -> tuple[np.ndarray, np.ndarray]:
    """Nominal LQR gains ``K (B, m, n)`` of ``(F0, G0, Q[i], R[i])`` by the same doubling; and ``ok (B,)``.

    The Riccati equation of the nominal LQR is that of the closed form with no vertex (``K2 = 0``,
    unscaled): the batched doubling and its final step apply as they are.
    """
    B, n, m = len(Q), F0.shape[-1], G0.shape[-1]
    with np.errstate(all="ignore"):
        A = np.broadcast_to(F0, (B, n, n))
        Gm = G0[None]
        H, status, _ = _doubling(A, Gm, Q, R, _DOUBLING_TOL, _DOUBLING_STEPS)
        _, K, residual = _final_step(A, Gm, Q, R, np.zeros((1, m, n)), H, m)
    ok = (status == _CONVERGED) & np.isfinite(K).all(axis=(1, 2)) & (residual <= residual_tol)
    return K, ok
