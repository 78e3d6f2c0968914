"""Monte Carlo tracking study on the uncertain model: the paper's Table 2 and Figs. 3-5 (Example 2).

Convention
----------
The absolute state ``s`` and the tracking error ``x = s - s_ref`` use the layout of
:data:`rrlqr.vehicles.STATE_LABELS`, so ``x = [e_v; e_p]`` over (north, east, down, yaw) as in Example 2
(error = measured minus reference). The command is

    u_k = u_ff_k + K x_k,

where the feedforward ``u_ff_k`` inverts the *nominal* model along the reference. The input is in the model's
own units: for Example 2 that is the *normalized* velocity command of the identified model
(``v_{k+1} = Xi0 v_k + 0.01 u_k``; ``u_ff`` is then roughly the reference acceleration plus
``(1 - Xi0_ii) / 0.01`` times the reference velocity), not a setpoint in m/s.

The discrete reference
----------------------
A trajectory (``trajectories``, NED) is sampled at ``t_k = k dt``, ``k = 0..N``, into 8-vectors ``r_k``. The
reference is the nominal model driven by the feedforward:

    u_ff_k = G0^+ (r_{k+1} - F0 s_ref_k),   s_ref_{k+1} = F0 s_ref_k + G0 u_ff_k,   s_ref_0 = r_0.

For Example 2 ``G0`` acts on the velocity rows exactly, so the reference velocities and yaw rate equal the
trajectory's at every sample and the reference positions are their forward-Euler integral (within a few
millimetres of the continuous trajectory; :attr:`Reference.deviation_m` reports the largest gap). With this
choice the uncertain closed loop ``s_{k+1} = F(alpha_k) s_k + G(alpha_k) u_k`` gives, by linearity,

    x_{k+1} = step(x_k, K x_k, alpha_k) + sum_i alpha_k,i d_k,i,   d_k,i = F_i s_ref_k + G_i u_ff_k,

with ``step`` = :meth:`PolytopicModel.step`, the one physics function of the package. So zero uncertainty
and zero initial error give exactly zero error, and the reference enters only through the vertex terms
``d_k,i``. Regulation without a trajectory (the plain error model the regulator is designed on) is the
special case of a hover reference, for which every ``d_k,i`` vanishes on Example 2.

Monte Carlo
-----------
``runs`` flights of ``steps`` samples are advanced together as ``(runs, n)`` arrays. ``alpha_k`` is uniform
on the simplex (Dirichlet(1)), drawn for every flight at every step (time-varying) or once per flight
(time-invariant). Optional Gaussian process noise (added to ``x_{k+1}``) and measurement noise (added to the
state the gain sees). Every gain of one study sees the same random numbers (same seed): common random
numbers make the comparison between gains sharper.

Metrics (Table 2)
-----------------
Over the samples ``k = 0..N-1`` of one flight: ``||e||_L2 = sqrt(sum_k ||e_k||^2)`` (no ``dt``) and
``sigma = std_k ||e_k||``; both are averaged over the flights. ``||u||_L2`` is the norm of the whole command
``u_ff + K x`` (the feedback part alone is reported too). A flight whose state leaves
``|x_i| <= divergence_limit`` (or becomes non-finite) has diverged: a gain with any diverged flight is
reported as diverging, with the fraction of diverged flights and no metric numbers.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from trajectories import Figure8, Trajectory

from ._model import PolytopicModel
from ._riccati import nominal_lqr
from ._validation import as_matrix
from .vehicles import trajectory_states

__all__ = [
    "PAPER_TABLE2",
    "PAPER_X0",
    "GainResult",
    "MonteCarloResult",
    "Reference",
    "TrackingMetrics",
    "monte_carlo",
    "paper_gains",
    "paper_trajectory",
    "paper_x0",
    "reference_states",
]

#: The paper's initial condition as printed: 7 numbers for the 8 states of Example 2.
PAPER_X0 = (0.40, 0.33, -0.64, 0.01, 0.0, 0.01, 0.0)

#: Table 2 of the paper: ``(||e_v||_L2, sigma_v, ||e_p||_L2, sigma_p, ||u||_L2)`` per controller.
PAPER_TABLE2 = {
    "Theorem 1": (1.8996, 0.0347, 0.3366, 0.0060, 152.8521),
    "[26, Theorem 3]": (1.8503, 0.0338, 0.4185, 0.0073, 155.3303),
}

_CHUNK = 128  # steps per block of stored states (metrics are computed per block, vectorized)


# ---------------------------------------------------------------------------------------------------------
# Initial condition, trajectory and gains of the paper's Example 2
# ---------------------------------------------------------------------------------------------------------
def paper_x0(*, pad_index: int = 7) -> np.ndarray:
    """The paper's 7-number ``x0`` made an 8-vector by inserting a zero at ``pad_index``.

    Parameters
    ----------
    pad_index : int
        Position (0..7) of the missing entry. The default 7 reads the printed numbers as
        ``e_v = (0.40, 0.33, -0.64, 0.01)`` (m/s, rad/s) and ``e_p = (0, 0.01, 0)`` (m) with the yaw error
        (rad) missing.

    Returns
    -------
    (8,) ndarray
        ``x0 = [e_v; e_p]``.
    """
    if isinstance(pad_index, bool) or not isinstance(pad_index, int) or not 0 <= pad_index <= 7:
        raise ValueError(f"pad_index must be an integer in 0..7, got {pad_index!r}")
    return np.insert(np.array(PAPER_X0, dtype=float), pad_index, 0.0)


def paper_trajectory(*, duration_s: float = 30.0, amplitude_m: float = 0.4, mean_speed_m_s: float = 0.5,
                     ramp_s: float | None = 0.0, altitude_m: float = 1.0) -> Figure8:
    """The default reference: Gerono's 8 through the origin, NED, as in the authors' group's Bebop code.

    ``x = A sin(w t)``, ``y = (A / 2) sin(2 w t)``, ``w = 2 pi v_mean / (6.097 A)`` (the lap length is
    computed, 6.0972 A), with enough laps to cover ``duration_s``.

    Parameters
    ----------
    duration_s : float
        Flight time the reference must cover, s.
    amplitude_m : float
        ``A``, m.
    mean_speed_m_s : float
        ``v_mean``, m/s.
    ramp_s : float or None
        Start ramp, s. The default 0 is the classical abrupt start (reference velocity ``(A w, A w)`` at
        t = 0); a positive value starts the reference from rest (see :class:`trajectories.Figure8`).
    altitude_m : float
        Altitude, m (irrelevant to Example 2's error dynamics).

    Returns
    -------
    trajectories.Figure8
    """
    f = Figure8.from_mean_speed(mean_speed_m_s=mean_speed_m_s, amplitude_x_m=amplitude_m, laps=1,
                                ramp_s=0.0, altitude_m=altitude_m)
    ramp = 0.0 if ramp_s is None else float(ramp_s)
    laps = max(1, math.ceil((float(duration_s) + ramp) / f.period_s))
    return Figure8(period_s=f.period_s, amplitude_x_m=f.amplitude_x_m, amplitude_y_m=f.amplitude_y_m,
                   altitude_m=altitude_m, laps=laps, ramp_s=ramp_s)


def paper_gains(*, include_printed: bool = False) -> dict[str, np.ndarray]:
    """The gains of Table 2 on :func:`rrlqr.examples.quadrotor`, plus the nominal LQR, each ``(4, 8)``.

    ``"Theorem 1"`` is designed here (closed form, ``mu_bar = 1e10``, DARE of Theorem 2, the paper's
    weights); ``"[26, Theorem 3]"`` is the paper's printed ``K_ref[26]``; ``"nominal LQR"`` is
    :func:`nominal_lqr` with the same ``Q, R``. ``include_printed`` adds the paper's printed Theorem 1 gain
    as ``"Theorem 1 (printed)"``.
    """
    from . import examples
    from ._riccati import design

    ex = examples.quadrotor()
    gains = {
        "Theorem 1": design(ex.model, ex.weights, form="closed", mu=ex.mu, method="dare").K,
        "[26, Theorem 3]": np.array(examples.K_REF26_QUADROTOR),
        "nominal LQR": nominal_lqr(ex.model, ex.weights),
    }
    if include_printed:
        gains["Theorem 1 (printed)"] = np.array(examples.K_PAPER_QUADROTOR)
    return gains


# ---------------------------------------------------------------------------------------------------------
# Reference
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Reference:
    """The discrete reference of a study (see the module documentation).

    Attributes
    ----------
    time_s : (N + 1,) ndarray
        ``k dt``, s.
    states : (N + 1, 8) ndarray
        ``s_ref_k``, layout :data:`rrlqr.vehicles.STATE_LABELS`.
    feedforward : (N, m) ndarray
        ``u_ff_k``, in the model's input units.
    deviation_m : float
        Largest ``|s_ref_k - r_k|`` over the position and yaw rows (m, rad): the gap between the discrete
        reference and the sampled continuous trajectory.
    """

    time_s: np.ndarray
    states: np.ndarray
    feedforward: np.ndarray
    deviation_m: float


def reference_states(trajectory: Trajectory, *, model: PolytopicModel, steps: int) -> Reference:
    """The nominal model driven along ``trajectory`` by the feedforward, ``steps`` samples of ``model.dt``.

    Parameters
    ----------
    trajectory : trajectories.Trajectory
        NED trajectory.
    model : PolytopicModel
        Model with the state layout of :data:`rrlqr.vehicles.STATE_LABELS` (n = 8).
    steps : int
        ``N >= 1``.

    Returns
    -------
    Reference
    """
    if model.n != 8:
        raise ValueError(f"model must have the 8-state layout of rrlqr.vehicles, got n = {model.n}")
    N = _as_count("steps", steps)
    t = np.arange(N + 1) * model.dt
    r = trajectory_states(trajectory, t)
    G0_pinv = np.linalg.pinv(model.G0)
    s = np.empty_like(r)
    uff = np.empty((N, model.m))
    s[0] = r[0]
    F0, G0 = model.F0, model.G0
    for k in range(N):
        free = F0 @ s[k]
        uff[k] = G0_pinv @ (r[k + 1] - free)
        s[k + 1] = free + G0 @ uff[k]
    dev = float(np.abs(s[:, 4:] - r[:, 4:]).max())
    for a in (t, s, uff):
        a.flags.writeable = False
    return Reference(t, s, uff, dev)


# ---------------------------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class TrackingMetrics:
    """Table 2 metrics of one gain, averaged over the flights (see the module documentation).

    Attributes
    ----------
    e_v_L2, sigma_v : float
        Mean over flights of ``sqrt(sum_k ||e_v_k||^2)`` and of ``std_k ||e_v_k||`` (m/s, rad/s mixed).
    e_p_L2, sigma_p : float
        The same for the position error ``e_p`` (m, rad mixed).
    u_L2 : float
        Mean over flights of ``sqrt(sum_k ||u_k||^2)``, ``u = u_ff + K x`` (model input units).
    u_feedback_L2 : float
        The same for the feedback part ``K x`` alone.
    e_v_L2_spread, e_p_L2_spread, u_L2_spread : float
        Standard deviation over flights of the three L2 norms.
    """

    e_v_L2: float
    sigma_v: float
    e_p_L2: float
    sigma_p: float
    u_L2: float
    u_feedback_L2: float
    e_v_L2_spread: float
    e_p_L2_spread: float
    u_L2_spread: float

    def table_row(self) -> tuple[float, float, float, float, float]:
        """``(e_v_L2, sigma_v, e_p_L2, sigma_p, u_L2)``, the columns of Table 2."""
        return (self.e_v_L2, self.sigma_v, self.e_p_L2, self.sigma_p, self.u_L2)


@dataclass(frozen=True, eq=False)
class GainResult:
    """The outcome of one gain.

    Attributes
    ----------
    name : str
    K : (m, n) ndarray
    diverged : bool
        True if any flight diverged; then ``metrics`` and the time series are ``None``.
    diverged_fraction : float
        Fraction of the flights that diverged.
    diverged_at_step : int or None
        First step at which a flight diverged.
    metrics : TrackingMetrics or None
    mean_e_v_norm, mean_e_p_norm : (N,) ndarray or None
        Mean over flights of ``||e_v_k||`` and ``||e_p_k||`` (Fig. 4).
    mean_u_norm : (N,) ndarray or None
        Mean over flights of ``||u_k||`` (Fig. 5).
    mean_position_m : (N, 3) ndarray or None
        Mean over flights of the absolute position (north, east, down), m (Fig. 3).
    first_flight_position_m : (N, 3) ndarray or None
        Absolute position of flight 0, m.
    """

    name: str
    K: np.ndarray
    diverged: bool
    diverged_fraction: float
    diverged_at_step: int | None
    metrics: TrackingMetrics | None
    mean_e_v_norm: np.ndarray | None
    mean_e_p_norm: np.ndarray | None
    mean_u_norm: np.ndarray | None
    mean_position_m: np.ndarray | None
    first_flight_position_m: np.ndarray | None

    def summary(self) -> dict[str, Any]:
        """JSON-ready dictionary (no time series)."""
        out: dict[str, Any] = {"name": self.name, "K": self.K.tolist(), "diverged": self.diverged,
                               "diverged_fraction": self.diverged_fraction,
                               "diverged_at_step": self.diverged_at_step}
        if self.metrics is not None:
            out.update({k: float(v) for k, v in vars(self.metrics).items()})
        return out


@dataclass(frozen=True, eq=False)
class MonteCarloResult:
    """A whole study: settings, reference and one :class:`GainResult` per gain (in the order given)."""

    runs: int
    steps: int
    seed: int
    time_varying: bool
    x0: np.ndarray
    process_noise_std: np.ndarray
    measurement_noise_std: np.ndarray
    dt: float
    reference: Reference
    gains: tuple[GainResult, ...]

    def __getitem__(self, name: str) -> GainResult:
        for g in self.gains:
            if g.name == name:
                return g
        raise KeyError(name)

    def ratio(self, numerator: str, denominator: str, field_name: str) -> float | None:
        """``metrics.field_name`` of one gain over another's (``None`` if either diverged or divides by 0)."""
        a, b = self[numerator].metrics, self[denominator].metrics
        if a is None or b is None or getattr(b, field_name) == 0.0:
            return None
        return float(getattr(a, field_name) / getattr(b, field_name))


# ---------------------------------------------------------------------------------------------------------
# The study
# ---------------------------------------------------------------------------------------------------------
def _as_count(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def _as_std(name: str, value: Any, n: int) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name} must be a non-negative number or {n} non-negative numbers")
    return a


def _draw_alpha(rng: np.random.Generator, shape: tuple[int, ...], V: int) -> np.ndarray:
    """Uniform points of the simplex (Dirichlet(1)) of shape ``(*shape, V)``."""
    if V == 1:
        return np.ones((*shape, 1))
    e = rng.standard_exponential((*shape, V))
    return e / e.sum(axis=-1, keepdims=True)


def _fly(model: PolytopicModel, K: np.ndarray, ref: Reference, x0: np.ndarray, *, runs: int, seed: int,
         time_varying: bool, w_std: np.ndarray, v_std: np.ndarray, limit: float,
         progress: Callable[[int], None] | None) -> dict[str, Any]:
    """Advance ``runs`` flights of one gain; return per-flight sums and per-step means."""
    M, N, n, V = runs, ref.feedforward.shape[0], model.n, model.V
    rng = np.random.default_rng(seed)
    uff = np.asarray(ref.feedforward)
    # d_k,i = F_i s_ref_k + G_i u_ff_k, shape (N, V, n)
    D = np.einsum("vij,kj->kvi", model.F, ref.states[:N]) + np.einsum("vij,kj->kvi", model.G, uff)
    KT = np.ascontiguousarray(K.T)
    x = np.tile(x0, (M, 1))
    alpha_fixed = None if time_varying else _draw_alpha(rng, (M,), V)
    use_w, use_v = bool(np.any(w_std > 0)), bool(np.any(v_std > 0))
    alive = np.ones(M, dtype=bool)
    first_bad: int | None = None
    sums = {k: np.zeros(M) for k in ("v2", "v1", "p2", "p1", "u2", "f2")}
    series = {"v": np.empty(N), "p": np.empty(N), "u": np.empty(N)}
    mean_pos, pos0 = np.empty((N, 3)), np.empty((N, 3))
    Xc = np.empty((_CHUNK, M, n))
    Uc = np.empty((_CHUNK, M, model.m))
    with np.errstate(over="ignore", invalid="ignore"):
        for k0 in range(0, N, _CHUNK):
            c = min(_CHUNK, N - k0)
            A = _draw_alpha(rng, (c, M), V) if time_varying else None
            W = rng.standard_normal((c, M, n)) * w_std if use_w else None
            E = rng.standard_normal((c, M, n)) * v_std if use_v else None
            for j in range(c):
                a = alpha_fixed if A is None else A[j]
                Xc[j] = x
                ufb = (x + E[j]) @ KT if E is not None else x @ KT
                Uc[j] = ufb
                x = model.step(x, ufb, a) + a @ D[k0 + j]
                if W is not None:
                    x += W[j]
                if not np.abs(x).max() <= limit:  # also catches NaN
                    bad = ~(np.abs(x) <= limit).all(axis=1)
                    if first_bad is None:
                        first_bad = k0 + j + 1
                    alive &= ~bad
                    x[bad] = 0.0
            X, U = Xc[:c], Uc[:c]
            U_tot = U + uff[k0:k0 + c, None, :]
            ev = np.einsum("kmi,kmi->km", X[..., :4], X[..., :4])
            ep = np.einsum("kmi,kmi->km", X[..., 4:], X[..., 4:])
            eu = np.einsum("kmi,kmi->km", U_tot, U_tot)
            ef = np.einsum("kmi,kmi->km", U, U)
            sv, sp, su = np.sqrt(ev), np.sqrt(ep), np.sqrt(eu)
            sums["v2"] += ev.sum(0)
            sums["v1"] += sv.sum(0)
            sums["p2"] += ep.sum(0)
            sums["p1"] += sp.sum(0)
            sums["u2"] += eu.sum(0)
            sums["f2"] += ef.sum(0)
            series["v"][k0:k0 + c] = sv.mean(1)
            series["p"][k0:k0 + c] = sp.mean(1)
            series["u"][k0:k0 + c] = su.mean(1)
            ref_pos = ref.states[k0:k0 + c, 4:7]
            mean_pos[k0:k0 + c] = ref_pos + X[:, :, 4:7].mean(1)
            pos0[k0:k0 + c] = ref_pos + X[:, 0, 4:7]
            if progress is not None:
                progress(c)
    return {"sums": sums, "series": series, "alive": alive, "first_bad": first_bad, "mean_pos": mean_pos,
            "pos0": pos0}


def _gain_result(name: str, K: np.ndarray, out: dict[str, Any], N: int) -> GainResult:
    alive = out["alive"]
    frac = float(1.0 - alive.mean())
    K = K.copy()
    K.flags.writeable = False
    if not alive.all():
        return GainResult(name, K, True, frac, out["first_bad"], None, None, None, None, None, None)
    s = out["sums"]

    def sigma(s1: np.ndarray, s2: np.ndarray) -> np.ndarray:
        return np.sqrt(np.maximum(s2 / N - (s1 / N) ** 2, 0.0))

    Lv, Lp, Lu, Lf = (np.sqrt(s[key]) for key in ("v2", "p2", "u2", "f2"))
    metrics = TrackingMetrics(
        e_v_L2=float(Lv.mean()), sigma_v=float(sigma(s["v1"], s["v2"]).mean()),
        e_p_L2=float(Lp.mean()), sigma_p=float(sigma(s["p1"], s["p2"]).mean()),
        u_L2=float(Lu.mean()), u_feedback_L2=float(Lf.mean()),
        e_v_L2_spread=float(Lv.std()), e_p_L2_spread=float(Lp.std()), u_L2_spread=float(Lu.std()))
    ser = out["series"]
    return GainResult(name, K, False, 0.0, None, metrics, ser["v"], ser["p"], ser["u"], out["mean_pos"],
                      out["pos0"])


def monte_carlo(model: PolytopicModel, gains: Mapping[str, Any], *, trajectory: Trajectory | None = None,
                x0: Any = None, runs: int = 1000, steps: int = 3000, seed: int = 0, time_varying: bool = True,
                process_noise_std: Any = 0.0, measurement_noise_std: Any = 0.0, divergence_limit: float = 1e6,
                progress: Callable[[int], None] | None = None) -> MonteCarloResult:
    """Fly ``runs`` uncertain closed loops of ``steps`` samples for each gain, all flights at once.

    Parameters
    ----------
    model : PolytopicModel
        Model in the 8-state layout of :data:`rrlqr.vehicles.STATE_LABELS` (e.g.
        ``rrlqr.examples.quadrotor().model``), m = 4.
    gains : mapping of str to (m, n) array_like
        Named gains, ``u = u_ff + K x``.
    trajectory : trajectories.Trajectory, optional
        NED reference; default :func:`paper_trajectory` (Gerono's 8, A = 0.4 m, v_mean = 0.5 m/s).
    x0 : (n,) array_like, optional
        Initial tracking error ``s_0 - s_ref_0``; default :func:`paper_x0`.
    runs : int
        Number of flights M.
    steps : int
        Samples per flight N (duration ``N * model.dt``).
    seed : int
        Seed of the :class:`numpy.random.Generator` (the same random numbers for every gain).
    time_varying : bool
        Draw ``alpha`` at every step (True) or once per flight (False).
    process_noise_std : float or (n,) array_like
        Standard deviation of the Gaussian noise added to each state at each step (state units).
    measurement_noise_std : float or (n,) array_like
        Standard deviation of the Gaussian noise on the state fed back (state units).
    divergence_limit : float
        A flight diverges when some ``|x_i|`` exceeds this (state units).
    progress : callable, optional
        Called with the number of steps just advanced (``runs`` flights each), e.g. ``tqdm.update``.

    Returns
    -------
    MonteCarloResult

    Raises
    ------
    ValueError
        Bad sizes, counts, noise levels or trajectory frame.

    Examples
    --------
    >>> from rrlqr import examples
    >>> ex = examples.quadrotor()
    >>> res = monte_carlo(ex.model, {"K26": examples.K_REF26_QUADROTOR}, runs=4, steps=50, seed=1)
    >>> res["K26"].diverged
    False
    """
    if model.n != 8:
        raise ValueError(f"model must have the 8-state layout of rrlqr.vehicles, got n = {model.n}")
    M = _as_count("runs", runs)
    N = _as_count("steps", steps)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    limit = float(divergence_limit)
    if not (math.isfinite(limit) and limit > 0):
        raise ValueError(f"divergence_limit must be finite and > 0, got {divergence_limit!r}")
    if not isinstance(gains, Mapping) or not gains:
        raise ValueError("gains must be a non-empty mapping of name to (m, n) gain")
    Ks = {str(name): as_matrix(f"gain {name!r}", K, shape=(model.m, model.n)) for name, K in gains.items()}
    x0v = paper_x0() if x0 is None else as_matrix("x0", x0, shape=(model.n,))
    w_std = _as_std("process_noise_std", process_noise_std, model.n)
    v_std = _as_std("measurement_noise_std", measurement_noise_std, model.n)
    traj = paper_trajectory(duration_s=N * model.dt) if trajectory is None else trajectory
    ref = reference_states(traj, model=model, steps=N)
    results = []
    for name, K in Ks.items():
        out = _fly(model, K, ref, x0v, runs=M, seed=int(seed), time_varying=bool(time_varying), w_std=w_std,
                   v_std=v_std, limit=limit, progress=progress)
        results.append(_gain_result(name, K, out, N))
    for a in (x0v, w_std, v_std):
        a.flags.writeable = False
    return MonteCarloResult(M, N, int(seed), bool(time_varying), x0v, w_std, v_std, model.dt, ref,
                            tuple(results))

