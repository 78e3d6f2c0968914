"""Baselines for the comparison of Section V: the nominal LQR and three LMI state-feedback designs.

Every design here returns a :class:`BaselineResult`; infeasibility and solver failures are *results*
(``status``), never exceptions. The LMI designs and the quadratic-stability certificate need the optional
``lmi`` extra (cvxpy with the Clarabel solver; SCS is the fallback). cvxpy is imported only inside the
functions that need it, so ``import rrlqr`` works without it.

Conventions: ``u = K x``, vertex ``i`` of the polytope is ``(A_i, B_i) = (F0 + rho F_i, G0 + G_i)`` (the model
as given is ``rho = 1``), and the closed loop at vertex ``i`` is ``A_i + B_i K``.

Designs
-------
* :func:`lqr_nominal`: the LQR of ``(F0, G0, Q, R)`` (:func:`scipy.linalg.solve_discrete_are`), which ignores
  the uncertainty.
* :func:`quadratic_stabilization`: one Lyapunov matrix for all vertices (Bernussou, Peres and Geromel,
  Systems & Control Letters 13, 1989, discrete-time form): ``X > 0``, ``Y`` with

      [[X, (A_i X + B_i Y)^T], [A_i X + B_i Y, X]] > 0  for every i,   K = Y X^-1.

* :func:`extended_lmi`: vertex-dependent Lyapunov matrices and a common slack (de Oliveira, Bernussou and
  Geromel, Systems & Control Letters 37, 1999): ``P_i``, ``G``, ``W`` with

      [[P_i, A_i G + B_i W], [(A_i G + B_i W)^T, G + G^T - P_i]] > 0  for every i,   K = W G^-1.

* :func:`hinf_extended`: robust H-infinity state feedback by the extended characterization (de Oliveira,
  Geromel and Bernussou, Int. J. Control 75, 2002; most likely the paper's reference [26, Theorem 3]) for
  ``x+ = A_i x + B_i u + Bw w``, ``z = Cz x + Dz u + Dw w``: ``P_i``, ``G``, ``L`` and ``g = gamma^2`` with

      [[P_i, A_i G + B_i L, Bw, 0],
       [*, G + G^T - P_i, 0, (Cz G + Dz L)^T],
       [*, *, I, Dw^T],
       [*, *, *, g I]] > 0  for every i,   K = L G^-1,

  which guarantees ``||T_zw||_inf < gamma`` at every frozen point of the polytope.

Strict inequalities
-------------------
The conditions above are strict. The stabilization conditions and the certificate are homogeneous, so they
are normalized (``X <= I``, ``P_i <= I``) and solved as "maximize ``t`` subject to every LMI ``>= t I``";
the design is declared feasible when ``t > eps`` (default ``eps = 1e-9``). The H-infinity condition with a
fixed gamma is solved the same way (it is not homogeneous: its identity blocks set the scale, ``t <= 1``).
With gamma minimized the LMIs are imposed as ``>= eps I`` and ``gamma`` is capped at ``gamma_max``; there
the solver's infeasibility certificate decides.

How small ``t`` gets before the limit depends on the problem's scaling: on Example 1 ``t`` falls roughly
quadratically to zero at the limit and ``eps`` between 1e-6 and 1e-9 moves the quadratic-stabilization
limit by less than 1e-3. On Example 2 (100 Hz sampling, closed-loop poles near 1, ill-conditioned ``X``)
``t`` is below 1e-7 over a wide band of rho before the limit, so ``eps = 1e-8`` reports about 23 where
``eps = 1e-9`` reports about 30 (the extended LMI is about 30 for both). ``eps = 1e-9`` sits below
Clarabel's default feasibility tolerance (1e-8) on purpose: the LMI answer only produces a gain, and the
gain is then checked in floating point by the margin searches (spectral radius, or the eigenvalues of the
certificate's ``P - A^T P A``), so a too-optimistic solver answer cannot turn into a false claim.

Every gain returned is recovered from the solution in floating point; the margin searches then verify the
gain itself (spectral radius or :func:`quadratic_certificate`), never the solver's word alone.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ._model import PolytopicModel, Weights
from ._riccati import ConvergenceError, nominal_lqr
from ._validation import as_matrix, as_positive_scalar
from .validation import MissingExtraError

__all__ = [
    "BaselineResult",
    "CertificateResult",
    "MissingExtraError",
    "Solver",
    "Status",
    "certifier",
    "designer",
    "extended_lmi",
    "hinf_extended",
    "lqr_nominal",
    "quadratic_certificate",
    "quadratic_stabilization",
]

Status = Literal["optimal", "infeasible", "solver_error"]
Solver = Literal["auto", "CLARABEL", "SCS"]
_SOLVERS = ("auto", "CLARABEL", "SCS")
#: Per-solver feasibility threshold on the margin ``t`` (SCS is a first-order method, less accurate).
_EPS_SCS = 1e-6


def _cvxpy() -> Any:
    try:
        import cvxpy as cp
    except ImportError:
        raise MissingExtraError("the LMI baselines need cvxpy: install the 'lmi' extra "
                                "(pip install 'rrlqr[lmi]')") from None
    return cp


@dataclass(frozen=True, eq=False)
class BaselineResult:
    """Outcome of one baseline design.

    Attributes
    ----------
    K : (m, n) ndarray or None
        The gain (``u = K x``), ``None`` unless ``status == "optimal"``.
    status : {"optimal", "infeasible", "solver_error"}
        ``"infeasible"``: the conditions have no solution with margin ``> eps`` (or, for the LQR, the DARE
        has no stabilizing solution). ``"solver_error"``: every solver tried failed.
    solve_time_s : float
        Wall-clock time of the whole design in seconds: problem set-up, solve and gain recovery.
    gamma : float or None
        The H-infinity bound guaranteed by the design (H-infinity only).
    detail : str
        One line: solver, margin ``t`` reached, or the error.
    method : str
        Which design produced the result.
    margin : float
        The LMI margin ``t`` reached (``nan`` for the LQR).
    """

    K: np.ndarray | None
    status: Status
    solve_time_s: float
    gamma: float | None = None
    detail: str = ""
    method: str = ""
    margin: float = float("nan")


@dataclass(frozen=True, eq=False)
class CertificateResult:
    """Outcome of :func:`quadratic_certificate`.

    Attributes
    ----------
    certified : bool
        A common ``P`` was found and verified in floating point: ``P > 0`` and
        ``P - (A_i + B_i K)^T P (A_i + B_i K) > 0`` at every vertex, so the closed loop is stable for every
        sequence ``alpha_k`` of the simplex (time-varying uncertainty).
    margin : float
        The largest ``t`` with ``P <= I`` and ``P - A_cl,i^T P A_cl,i >= t I`` (dimensionless, ``<= 1``).
        Then ``V(x) = x^T P x`` satisfies ``V(x_{k+1}) <= (1 - t) V(x_k)`` along every trajectory.
    rate_bound : float
        ``sqrt(1 - t)`` when certified (a bound on the per-step contraction of ``sqrt(V)``, ``< 1``; equal
        to ``r`` for ``A_cl = r I``), ``inf`` otherwise. An upper bound on the decay rate, usually well
        above the spectral radius (the normalization ``P <= I`` ties ``t`` to the identity).
    P : (n, n) ndarray or None
        The Lyapunov matrix, when certified.
    status : {"optimal", "infeasible", "solver_error"}
        ``"infeasible"``: no common quadratic Lyapunov function with margin ``> eps``.
    solve_time_s : float
        Wall-clock time in seconds.
    detail : str
    """

    certified: bool
    margin: float
    rate_bound: float
    P: np.ndarray | None
    status: Status
    solve_time_s: float
    detail: str = ""


# ---------------------------------------------------------------------------------------------------------
# Nominal LQR.
# ---------------------------------------------------------------------------------------------------------
def lqr_nominal(model: PolytopicModel, weights: Weights) -> BaselineResult:
    """LQR gain of the nominal model ``(F0, G0)`` with weights ``Q (n, n)``, ``R (m, m)``.

    ``K = -(R + G0^T P G0)^-1 G0^T P F0`` with ``P`` the stabilizing solution of the DARE. The vertices are
    ignored (so the gain does not depend on rho). ``weights.P0`` is not used.

    Returns
    -------
    BaselineResult
        ``status == "infeasible"`` when the DARE has no stabilizing solution (e.g. ``(F0, G0)`` not
        stabilizable).

    Examples
    --------
    >>> from rrlqr import examples
    >>> ex = examples.paper1()
    >>> lqr_nominal(ex.model, ex.weights).K.shape
    (1, 4)
    """
    t0 = time.perf_counter()
    try:
        K = nominal_lqr(model, weights)
    except ConvergenceError as exc:
        return BaselineResult(None, "infeasible", time.perf_counter() - t0, detail=str(exc), method="lqr")
    return BaselineResult(K, "optimal", time.perf_counter() - t0, detail="scipy solve_discrete_are",
                          method="lqr")


# ---------------------------------------------------------------------------------------------------------
# The LMI problems, built once with rho as a cvxpy Parameter (DPP), so that a margin search re-solves
# without re-compiling.
# ---------------------------------------------------------------------------------------------------------
def _check_solver(solver: str) -> str:
    if solver not in _SOLVERS:
        raise ValueError(f"solver must be one of {', '.join(_SOLVERS)}, got {solver!r}")
    return solver


def _sym(M: Any) -> Any:
    return 0.5 * (M + M.T)


@dataclass(eq=False)
class _Sdp:
    """A parametrized SDP: ``solve(rho)`` -> (status, t or objective, detail)."""

    problem: Any
    rho: Any
    kind: Literal["margin", "objective"]
    eps: float
    solver: str
    extras: dict[str, Any] = field(default_factory=dict)

    def run(self, rho: float) -> tuple[Status, float, str]:
        cp = _cvxpy()
        self.rho.value = float(rho)
        order = ["CLARABEL", "SCS"] if self.solver == "auto" else [self.solver]
        last = ""
        for name in order:
            try:
                with warnings.catch_warnings():
                    # cvxpy warns on inaccurate solutions; the status says so and is reported in ``detail``.
                    warnings.simplefilter("ignore", UserWarning)
                    if name == "SCS":
                        self.problem.solve(solver="SCS", eps_abs=1e-9, eps_rel=1e-9, max_iters=5_000)
                    else:
                        self.problem.solve(solver=name)
            except cp.error.SolverError as exc:
                last = f"{name}: {exc}".splitlines()[0]
                continue
            st = self.problem.status
            if self.kind == "objective" and st in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
                return "infeasible", float("nan"), f"{name}: {st}"
            accurate = st == cp.OPTIMAL
            # An inaccurate optimum of a first-order solver is not trusted for an objective value (gamma).
            usable = accurate or (st == cp.OPTIMAL_INACCURATE and (self.kind == "margin" or name != "SCS"))
            if usable and self.problem.value is not None:
                eps = self.eps if name != "SCS" else max(self.eps, _EPS_SCS)
                val = float(self.problem.value)
                tag = "" if accurate else " (inaccurate)"
                if self.kind == "margin":
                    if val > eps:
                        return "optimal", val, f"{name}: margin t = {val:.3g}{tag}"
                    return "infeasible", val, f"{name}: margin t = {val:.3g} <= eps = {eps:g}{tag}"
                return "optimal", val, f"{name}: {st}"
            last = f"{name}: status {st}"
        return "solver_error", float("nan"), last or "no solver ran"


def _vertex_data(model: PolytopicModel) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``(F0, rho F_i, B_i)`` per vertex; ``A_i X = F0 X + rho (F_i X)`` keeps the problem DPP."""
    return [(model.F0, model.F[i], model.G0 + model.G[i]) for i in range(model.V)]


def _build_quadratic(model: PolytopicModel, *, eps: float, solver: str) -> tuple[_Sdp, Callable[[], Any]]:
    cp = _cvxpy()
    n, m = model.n, model.m
    rho = cp.Parameter(nonneg=True, value=1.0)
    X = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((m, n))
    t = cp.Variable()
    cons = [X << np.eye(n)]
    for F0, Fi, Bi in _vertex_data(model):
        AX = F0 @ X + rho * (Fi @ X) + Bi @ Y
        cons.append(_sym(cp.bmat([[X, AX.T], [AX, X]])) >> t * np.eye(2 * n))
    sdp = _Sdp(cp.Problem(cp.Maximize(t), cons), rho, "margin", eps, solver)

    def gain() -> np.ndarray:
        Xv = 0.5 * (X.value + X.value.T)
        return np.linalg.solve(Xv, Y.value.T).T  # K = Y X^-1, X symmetric

    return sdp, gain


def _build_extended(model: PolytopicModel, *, eps: float, solver: str) -> tuple[_Sdp, Callable[[], Any]]:
    cp = _cvxpy()
    n, m = model.n, model.m
    rho = cp.Parameter(nonneg=True, value=1.0)
    G = cp.Variable((n, n))
    W = cp.Variable((m, n))
    t = cp.Variable()
    cons = []
    for F0, Fi, Bi in _vertex_data(model):
        P = cp.Variable((n, n), symmetric=True)
        AG = F0 @ G + rho * (Fi @ G) + Bi @ W
        cons += [P << np.eye(n), _sym(cp.bmat([[P, AG], [AG.T, G + G.T - P]])) >> t * np.eye(2 * n)]
    sdp = _Sdp(cp.Problem(cp.Maximize(t), cons), rho, "margin", eps, solver)

    def gain() -> np.ndarray:
        return np.linalg.solve(G.value.T, W.value.T).T  # K = W G^-1

    return sdp, gain


def _hinf_channel(model: PolytopicModel, Bw: Any, Cz: Any, Dz: Any, Dw: Any
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    n, m = model.n, model.m
    Bw = as_matrix("Bw", Bw)
    if Bw.ndim != 2 or Bw.shape[0] != n:
        raise ValueError(f"Bw must have shape ({n}, q), got {Bw.shape}")
    Cz = as_matrix("Cz", Cz)
    if Cz.ndim != 2 or Cz.shape[1] != n:
        raise ValueError(f"Cz must have shape (p, {n}), got {Cz.shape}")
    p, q = Cz.shape[0], Bw.shape[1]
    Dz = as_matrix("Dz", Dz, shape=(p, m))
    Dw = np.zeros((p, q)) if Dw is None else as_matrix("Dw", Dw, shape=(p, q))
    return Bw, Cz, Dz, Dw


def _build_hinf(model: PolytopicModel, *, Bw: np.ndarray, Cz: np.ndarray, Dz: np.ndarray, Dw: np.ndarray,
                gamma: float | None, gamma_max: float, eps: float, solver: str
                ) -> tuple[_Sdp, Callable[[], Any]]:
    cp = _cvxpy()
    n, m = model.n, model.m
    p, q = Cz.shape[0], Bw.shape[1]
    rho = cp.Parameter(nonneg=True, value=1.0)
    G = cp.Variable((n, n))
    L = cp.Variable((m, n))
    N = 2 * n + p + q
    if gamma is None:
        g = cp.Variable(nonneg=True)
        lower = eps * np.eye(N)
    else:
        g = gamma**2
        t = cp.Variable()
        lower = t * np.eye(N)
    cons = []
    for F0, Fi, Bi in _vertex_data(model):
        P = cp.Variable((n, n), symmetric=True)
        AG = F0 @ G + rho * (Fi @ G) + Bi @ L
        CG = Cz @ G + Dz @ L
        M = cp.bmat([
            [P, AG, Bw, np.zeros((n, p))],
            [AG.T, G + G.T - P, np.zeros((n, q)), CG.T],
            [Bw.T, np.zeros((q, n)), np.eye(q), Dw.T],
            [np.zeros((p, n)), CG, Dw, g * np.eye(p)],
        ])
        cons.append(_sym(M) >> lower)
    if gamma is None:
        cons.append(g <= gamma_max**2)
        sdp = _Sdp(cp.Problem(cp.Minimize(g), cons), rho, "objective", eps, solver)
    else:
        sdp = _Sdp(cp.Problem(cp.Maximize(t), cons), rho, "margin", eps, solver)

    def gain() -> np.ndarray:
        return np.linalg.solve(G.value.T, L.value.T).T  # K = L G^-1

    return sdp, gain


def _finish(method: str, sdp: _Sdp, gain: Callable[[], np.ndarray], rho: float, t0: float,
            gamma: float | None) -> BaselineResult:
    status, val, detail = sdp.run(rho)
    K = None
    g_out = gamma
    if status == "optimal":
        try:
            K = gain()
        except (np.linalg.LinAlgError, TypeError, AttributeError) as exc:
            status, detail = "solver_error", f"{detail}; gain recovery failed: {exc}"
        else:
            if not np.all(np.isfinite(K)):
                K, status, detail = None, "solver_error", f"{detail}; non-finite gain"
        if gamma is None and sdp.kind == "objective" and K is not None:
            g_out = float(np.sqrt(max(val, 0.0)))
    margin = val if sdp.kind == "margin" else float("nan")
    return BaselineResult(K if status == "optimal" else None, status, time.perf_counter() - t0,
                          gamma=g_out if status == "optimal" else None, detail=detail, method=method,
                          margin=margin)


def _check_eps(eps: float) -> float:
    return as_positive_scalar("eps", eps)


def quadratic_stabilization(model: PolytopicModel, *, solver: Solver = "auto", eps: float = 1e-9
                            ) -> BaselineResult:
    """Quadratic stabilization: one Lyapunov matrix for every vertex, ``K = Y X^-1``.

    Parameters
    ----------
    model : PolytopicModel
        Vertices ``(F0 + F_i, G0 + G_i)``, ``F0 (n, n)``, ``G0 (n, m)``.
    solver : {"auto", "CLARABEL", "SCS"}
        ``"auto"``: Clarabel, then SCS if Clarabel fails.
    eps : float
        Strictness margin: feasible when the normalized margin ``t > eps`` (module notes).

    Returns
    -------
    BaselineResult
        The gain stabilizes the polytope for time-varying ``alpha`` (``V(x) = x^T X^-1 x``).
    """
    _check_solver(solver)
    t0 = time.perf_counter()
    sdp, gain = _build_quadratic(model, eps=_check_eps(eps), solver=solver)
    return _finish("quadratic", sdp, gain, 1.0, t0, None)


def extended_lmi(model: PolytopicModel, *, solver: Solver = "auto", eps: float = 1e-9) -> BaselineResult:
    """Extended LMI (de Oliveira, Bernussou and Geromel, 1999): vertex Lyapunov matrices, ``K = W G^-1``.

    Parameters
    ----------
    model : PolytopicModel
    solver : {"auto", "CLARABEL", "SCS"}
    eps : float
        Strictness margin on the normalized margin ``t`` (module notes).

    Returns
    -------
    BaselineResult
        The gain stabilizes every frozen point of the polytope (parameter-dependent Lyapunov function
        ``x^T (sum_i alpha_i P_i)^-1 x``); time-varying alpha is *not* covered.
    """
    _check_solver(solver)
    t0 = time.perf_counter()
    sdp, gain = _build_extended(model, eps=_check_eps(eps), solver=solver)
    return _finish("extended", sdp, gain, 1.0, t0, None)


def hinf_extended(model: PolytopicModel, *, Bw: Any, Cz: Any, Dz: Any, Dw: Any = None,
                  gamma: float | None = None, gamma_max: float = 1e4, solver: Solver = "auto",
                  eps: float = 1e-9) -> BaselineResult:
    """Robust H-infinity state feedback by the extended characterization, ``K = L G^-1``.

    de Oliveira, Geromel and Bernussou (Int. J. Control 75(9), 2002), the condition in the module notes.

    Parameters
    ----------
    model : PolytopicModel
        ``x+ = (F0 + F_i) x + (G0 + G_i) u + Bw w`` at vertex i.
    Bw : (n, q) array_like
        Disturbance input matrix (the same at every vertex).
    Cz : (p, n) array_like
        Performance output, state part: ``z = Cz x + Dz u + Dw w``.
    Dz : (p, m) array_like
        Performance output, input part.
    Dw : (p, q) array_like, optional
        Feedthrough from ``w`` to ``z``; default zero.
    gamma : float, optional
        ``None``: minimize gamma (up to ``gamma_max``). A number: the feasibility problem for that bound.
    gamma_max : float
        Cap on the minimized gamma; a polytope needing more counts as infeasible.
    solver : {"auto", "CLARABEL", "SCS"}
    eps : float
        Strictness margin (module notes).

    Returns
    -------
    BaselineResult
        ``gamma`` is the guaranteed bound on ``||T_zw||_inf`` at every frozen point of the polytope.
    """
    _check_solver(solver)
    Bw, Cz, Dz, Dw = _hinf_channel(model, Bw, Cz, Dz, Dw)
    g = None if gamma is None else as_positive_scalar("gamma", gamma)
    t0 = time.perf_counter()
    sdp, gain = _build_hinf(model, Bw=Bw, Cz=Cz, Dz=Dz, Dw=Dw, gamma=g,
                            gamma_max=as_positive_scalar("gamma_max", gamma_max), eps=_check_eps(eps),
                            solver=solver)
    return _finish("hinf", sdp, gain, 1.0, t0, g)


_METHODS = ("quadratic", "extended", "hinf")


def designer(method: Literal["quadratic", "extended", "hinf"], model: PolytopicModel, *,
             solver: Solver = "auto", eps: float = 1e-9, **hinf: Any) -> Callable[[float], BaselineResult]:
    """A design function ``rho -> BaselineResult`` for the vertices ``(F0 + rho F_i, G0 + G_i)``.

    The SDP is built once with rho as a cvxpy parameter, so each call re-solves without re-compiling
    (about ten times faster than calling :func:`quadratic_stabilization` and friends on
    ``model.scaled(rho)``). ``solve_time_s`` of each result is the re-solve time.

    Parameters
    ----------
    method : {"quadratic", "extended", "hinf"}
    model : PolytopicModel
        Unscaled vertices.
    solver, eps
        As in :func:`quadratic_stabilization`.
    **hinf
        ``Bw``, ``Cz``, ``Dz`` and optionally ``Dw``, ``gamma``, ``gamma_max`` for ``method="hinf"``.
    """
    if method not in _METHODS:
        raise ValueError(f"method must be one of {', '.join(_METHODS)}, got {method!r}")
    _check_solver(solver)
    eps = _check_eps(eps)
    gamma: float | None = None
    if method == "quadratic":
        sdp, gain = _build_quadratic(model, eps=eps, solver=solver)
    elif method == "extended":
        sdp, gain = _build_extended(model, eps=eps, solver=solver)
    else:
        unknown = set(hinf) - {"Bw", "Cz", "Dz", "Dw", "gamma", "gamma_max"}
        if unknown:
            raise ValueError(f"unknown H-infinity option(s): {', '.join(sorted(unknown))}")
        if not {"Bw", "Cz", "Dz"} <= set(hinf):
            raise ValueError("method 'hinf' needs Bw, Cz and Dz")
        Bw, Cz, Dz, Dw = _hinf_channel(model, hinf["Bw"], hinf["Cz"], hinf["Dz"], hinf.get("Dw"))
        gamma = None if hinf.get("gamma") is None else as_positive_scalar("gamma", hinf["gamma"])
        sdp, gain = _build_hinf(model, Bw=Bw, Cz=Cz, Dz=Dz, Dw=Dw, gamma=gamma,
                                gamma_max=as_positive_scalar("gamma_max", hinf.get("gamma_max", 1e4)),
                                eps=eps, solver=solver)
    if method != "hinf" and hinf:
        raise ValueError(f"options {', '.join(sorted(hinf))} apply to method 'hinf' only")

    def design_at(rho: float) -> BaselineResult:
        return _finish(method, sdp, gain, float(rho), time.perf_counter(), gamma)

    return design_at


# ---------------------------------------------------------------------------------------------------------
# Quadratic-stability certificate of a given gain (time-varying alpha).
# ---------------------------------------------------------------------------------------------------------
def _verify(P: np.ndarray, Acl: np.ndarray) -> float:
    """Smallest eigenvalue of ``P`` and of every ``P - A^T P A`` (floating-point check of the certificate)."""
    worst = float(np.linalg.eigvalsh(P).min())
    for A in Acl:
        D = P - A.T @ P @ A
        worst = min(worst, float(np.linalg.eigvalsh(0.5 * (D + D.T)).min()))
    return worst


def certifier(n: int, V: int, *, solver: Solver = "auto", eps: float = 1e-9
              ) -> Callable[[np.ndarray], CertificateResult]:
    """A reusable certificate ``Acl (V, n, n) -> CertificateResult`` (the SDP is compiled once).

    Parameters
    ----------
    n, V : int
        State dimension and number of vertex closed loops.
    solver, eps
        As in :func:`quadratic_certificate`.
    """
    cp = _cvxpy()
    _check_solver(solver)
    eps = _check_eps(eps)
    if int(n) < 1 or int(V) < 1:
        raise ValueError(f"n and V must be >= 1, got {n} and {V}")
    n, V = int(n), int(V)
    A = [cp.Parameter((n, n)) for _ in range(V)]
    P = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    cons = [P << np.eye(n)]
    E = np.zeros((2 * n, 2 * n))
    E[:n, :n] = np.eye(n)
    # [[P - t I, (P A)^T], [P A, P]] >= 0  <=>  P - A^T P A >= t I (Schur complement, P > 0); DPP in A.
    for Ai in A:
        PA = P @ Ai
        cons.append(_sym(cp.bmat([[P, PA.T], [PA, P]])) - t * E >> 0)
    sdp = _Sdp(cp.Problem(cp.Maximize(t), cons), cp.Parameter(), "margin", eps, solver)

    def certify(Acl: np.ndarray) -> CertificateResult:
        t0 = time.perf_counter()
        Acl = np.asarray(Acl, dtype=float)
        if Acl.shape != (V, n, n):
            raise ValueError(f"closed loops must have shape ({V}, {n}, {n}), got {Acl.shape}")
        if not np.all(np.isfinite(Acl)):
            return CertificateResult(False, float("nan"), float("inf"), None, "infeasible",
                                     time.perf_counter() - t0, "non-finite closed loop")
        for Ai, val in zip(A, Acl, strict=True):
            Ai.value = val
        status, val, detail = sdp.run(0.0)
        if status != "optimal":
            return CertificateResult(False, val, float("inf"), None, status, time.perf_counter() - t0, detail)
        Pv = 0.5 * (P.value + P.value.T)
        check = _verify(Pv, Acl)
        if not check > 0.0:
            return CertificateResult(False, val, float("inf"), None, "infeasible", time.perf_counter() - t0,
                                     f"{detail}; floating-point check failed (min eigenvalue {check:.3g})")
        return CertificateResult(True, val, float(np.sqrt(max(1.0 - val, 0.0))), Pv, "optimal",
                                 time.perf_counter() - t0, detail)

    return certify


def quadratic_certificate(model: PolytopicModel, K: Any, *, solver: Solver = "auto", eps: float = 1e-9
                          ) -> CertificateResult:
    """Quadratic-stability certificate of ``u = K x`` for time-varying ``alpha_k`` on the simplex.

    Solves ``max t`` subject to ``P <= I`` and ``P - (A_i + B_i K)^T P (A_i + B_i K) >= t I`` at the V
    vertices, then checks the found ``P`` in floating point. A positive margin proves that
    ``V(x) = x^T P x`` decreases by the factor ``1 - t`` (or better) at every step, whatever the sequence
    ``alpha_k``, because the closed loop at any ``alpha`` is a convex combination of the vertex ones.

    Parameters
    ----------
    model : PolytopicModel
    K : (m, n) array_like
        The gain.
    solver : {"auto", "CLARABEL", "SCS"}
    eps : float
        Certified only when ``t > eps`` and the floating-point check passes.

    Returns
    -------
    CertificateResult
        ``margin`` is ``t``; ``rate_bound`` is ``sqrt(1 - t)`` (``inf`` when not certified).

    Examples
    --------
    >>> import numpy as np
    >>> from rrlqr import PolytopicModel
    >>> m = PolytopicModel(0.5 * np.eye(2), np.zeros((2, 1)), [np.zeros((2, 2))], [np.zeros((2, 1))])
    >>> c = quadratic_certificate(m, np.zeros((1, 2)))
    >>> bool(c.certified), round(c.rate_bound, 6)
    (True, 0.5)
    """
    K = as_matrix("K", K, shape=(model.m, model.n))
    return certifier(model.n, model.V, solver=solver, eps=eps)(model.vertex_closed_loops(K))
