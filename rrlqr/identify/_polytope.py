"""From parameter estimates to polytope vertices in coefficient space.

Every estimate is one point ``theta_s (P,)`` (all identified axes' coefficients side by side, one point per
log or window). The model's matrices are affine in ``theta`` (:mod:`rrlqr.identify._realize`), so a
polytope whose vertices contain the estimates in their convex hull gives a polytopic model that contains
every estimated model.

* ``"hull"``: the vertices are the estimates themselves, minus those that are convex combinations of the
  others (found by a linear program each). The polytope is the estimates' convex hull, exactly: inflation 1.
* ``"box"``: per axis, the box ``[min, max]`` of each coefficient; its ``2^P_axis`` corners. The axes share
  the vertex index (vertex ``v`` of the model takes corner ``v mod 2^P_axis`` of every axis, as the
  built-in ``px4`` model does), so each axis's box is covered exactly; a joint combination of two axes'
  extremes may not be.

Reduction when there are more than ``max_vertices`` vertices: keep ``max_vertices`` of them chosen by
farthest-point selection (first the farthest from the centroid, then repeatedly the point farthest from
those kept), then inflate the kept set about the centroid by the smallest factor ``s >= 1`` that puts
every estimate back inside (one linear program per estimate). ``s`` is reported as ``inflation``. When the
kept vertices do not span the estimates (no ``s`` does), the box in principal coordinates below replaces
them: a cap never makes this an error.

:func:`confidence_polytope` (what :func:`rrlqr.identify.identify` builds) covers *regions*, not points, per
axis:

1. Each estimate gets a confidence box, not in its coefficients but in :func:`physical` coordinates
   ``phi`` (the logarithms of the continuous-time denominator's coefficients and of the static gain, and
   the numerator's shape): a velocity loop near its poles' limit (a pole pair close to 1) has a region that
   is a thin curved sliver in the coefficients, and a box drawn there crosses into unstable, negative-gain
   models; in ``phi`` every point is a stable loop with a positive gain. With ``C_phi = J C_s J^T`` (``J``
   the Jacobian of ``phi``) ``= L L^T``, the box is ``phi_s + L z``, ``|z_i| <= h``,
   ``h = Phi^-1((1 + c^(1/k)) / 2)``: the ``k`` whitened coordinates of a Gaussian estimate are
   independent standard normals, so the truth lies in it with probability ``c`` (``c`` the
   ``confidence``; exact for first order, whose box maps onto a quadrilateral of the coefficients, to first
   order in the region's size for second order). For order 2 the box is over the denominator and the gain
   (``k = 3``) and the numerator's shape ``b2 / b1`` is held at its estimate: setpoints held over many
   samples do not resolve it (its variance is large and honest), and its extremes are zeros near ``z = -1``,
   a Nyquist-frequency artefact no velocity loop has, on which a designed gain would lean. Its ``2^k``
   corners, mapped to the coefficients, are the region's points.
   Directions the data do not resolve: the box is drawn along the eigenvectors of the boxed block of
   ``C_phi``; a direction whose standard deviation exceeds :data:`UNRESOLVED_SD` (a standard deviation of a
   logarithm: a relative one, 50 %) is held at the estimate, as the numerator's shape is, and the box is
   over the others (``h`` for their number, so that the truth's coordinates along them lie in it with
   probability ``c``). Such a region is no confidence region: first-order propagation over a factor of
   ``exp(h sigma)`` is no longer valid, and its corners (a fast pole that the data do not see, moved by a
   factor of hundreds, turning into a slow one) say nothing about the loop and swamp every other region. A
   region none of whose directions is resolved is the estimate itself. The description names every estimate
   so treated (the ``unresolved`` attribute, one entry per estimate).
2. Declared variation (``gain_range``, ``tau_range``, multipliers as :func:`rrlqr.vehicles.px4` takes them)
   maps each region point: the numerator scaled by the gain multiplier, each continuous-time pole
   ``s = ln(z) / dt`` divided by the time-constant multiplier (damping kept, static gain kept); the
   multipliers' extremes, and three time-constant multipliers between them (the map of the poles is
   curved), are taken.
3. The points of every estimate's region go into one set; its convex hull (``"hull"``) when it has at
   most ``max_vertices`` extreme points, otherwise (and for ``"box"``) the box in the set's principal
   coordinates (the singular vectors of the centred points; directions without extent dropped: a reduced
   coordinate system), ``2^r`` corners; when even that is over the cap, the simplex with a corner at the
   box's low corner and the opposite face through its high corner (``r + 1`` vertices). The box (or
   simplex) is drawn in the ``phi`` coordinates of the points (a box in the coefficients around a curved
   set would hold unstable models), its corners mapped to the coefficients, and inflated about its centre
   until every extreme point of the set is inside (linear programs): an outer approximation, checked. Only
   where that fails is the box drawn in the coefficients. For ``"hull"`` a third candidate: ``cap`` of the
   hull's vertices (farthest-point selection), each moved out from their centroid by the least factor that
   holds every point with the others (one linear program per extreme point; :func:`_supporting_scale`).
   Of the candidates, after the plausibility clip below, the one that holds the most extreme points, then
   needs the fewest clipped vertices, then spans the smallest ranges of gain and time constant is kept.
4. Plausibility: every vertex must be a stable velocity loop with a positive static gain (poles inside the
   circle of radius ``exp(-dt / TAU_MAX_S)``, for order 2 the zero inside the unit circle). A vertex that
   is not is pulled toward the axis's nominal to the farthest plausible point (bisection), and the
   description says so. The stable coefficient set of a first- or second-order denominator (an interval,
   the stability triangle) and the positive-gain half-space are convex, so the convex combinations of
   plausible vertices are plausible too.

The axes share the vertex index (vertex ``v`` takes vertex ``v mod V_axis`` of every axis, as the built-in
``px4`` model does): every axis's polytope is covered exactly; a joint combination of two axes' extremes
may not be. The confidence ``c`` is therefore per axis.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ._fit import TAU_MAX_S, _stable, static_gain, time_constant_s

# scipy.optimize, .spatial and .stats are imported where they are used: they take a good part of a second to
# import, and every command line imports this module (through the online regulator).

__all__ = ["UNRESOLVED_SD", "PolytopeFit", "coefficient_polytope", "coefficients", "confidence_polytope",
           "inside", "physical"]

PolytopeKind = Literal["hull", "box"]

#: Largest standard deviation of a direction of an estimate's confidence box in :func:`physical`
#: coordinates (logarithms: a relative standard deviation) that is boxed; beyond it the direction is not
#: resolved by the data and is held at the estimate (module documentation).
UNRESOLVED_SD = 0.5


def inside(point: np.ndarray, vertices: np.ndarray, *, tol: float = 1e-9) -> bool:
    """Whether ``point (P,)`` is a convex combination of ``vertices (V, P)`` (linear feasibility)."""
    from scipy import optimize

    V = np.asarray(vertices, dtype=float)
    p = np.asarray(point, dtype=float)
    scale = max(1.0, float(np.abs(V).max(initial=0.0)))
    # the coordinates scaled to at most 1, the weights' sum not: scaled with them, a sum off by far more
    # than the solver's tolerance would pass for coordinates of large magnitude
    A_eq = np.vstack([V.T / scale, np.ones((1, len(V)))])
    b_eq = np.concatenate([p / scale, [1.0]])
    res = optimize.linprog(np.zeros(len(V)), A_eq=A_eq, b_eq=b_eq, bounds=(0, None), method="highs")
    if res.status == 0:
        return bool(np.linalg.norm(A_eq @ res.x - b_eq) <= 1e-6 + tol / scale)
    return False


def _support(point: np.ndarray, center: np.ndarray, vertices: np.ndarray) -> tuple[float, np.ndarray | None]:
    """Smallest s with ``point`` in ``center + s (conv(vertices) - center)`` and the weights ``mu (V,)``
    that attain it, ``point - center = sum_i mu_i (v_i - center)``, ``sum(mu) = s`` (a linear program);
    ``(inf, None)`` if no s does."""
    from scipy import optimize

    D = (vertices - center).T  # (P, V)
    r = point - center
    if not np.any(r):
        return 0.0, np.zeros(len(vertices))
    res = optimize.linprog(np.ones(D.shape[1]), A_eq=D, b_eq=r, bounds=(0, None), method="highs")
    return (float(res.fun), res.x) if res.status == 0 else (float("inf"), None)


def _scale_needed(point: np.ndarray, center: np.ndarray, vertices: np.ndarray) -> float:
    """Smallest s with ``point`` in ``center + s (conv(vertices) - center)``; inf if no s does."""
    return _support(point, center, vertices)[0]


@dataclass(frozen=True)
class PolytopeFit:
    """Vertices in coefficient space and how well they cover the estimates.

    Attributes
    ----------
    nominal : (P,) ndarray
        The estimates' centroid.
    vertices : (V, P) ndarray
    kind : {"hull", "box"}
    covered : (S,) bool ndarray
        Estimate ``s`` lies in the polytope (``"box"``: each axis's part in that axis's box).
    inflation : float
        Factor applied about the centroid by the reduction (1 when none was needed).
    reduction : str
        What was done to respect ``max_vertices`` ("" when nothing).
    confidence : float or None
        Per-axis confidence level of the estimates' regions the polytope covers (None: the estimates as
        points, :func:`coefficient_polytope`).
    description : str
        What the polytope covers and how it was built, one line.
    construction : dict of int to str
        Per axis (index in the axis slices): "hull (exact)", "box in principal coordinates (outer
        approximation)", ... .
    clipped : str
        What the plausibility clip did ("" when nothing).
    unresolved : tuple of str
        One entry per estimate whose region has a direction the data do not resolve (held at the estimate;
        module documentation): which estimate, its largest standard deviation, what was boxed.
    """

    nominal: np.ndarray
    vertices: np.ndarray
    kind: str
    covered: np.ndarray
    inflation: float
    reduction: str
    confidence: float | None = None
    description: str = ""
    construction: dict[int, str] = field(default_factory=dict)
    clipped: str = ""
    unresolved: tuple[str, ...] = ()

    @property
    def coverage(self) -> float:
        """Fraction of the estimates inside the polytope."""
        return float(np.mean(self.covered)) if len(self.covered) else 1.0


def _extreme_points(points: np.ndarray) -> np.ndarray:
    unique = np.unique(points, axis=0)
    if len(unique) <= 2:
        return unique
    keep = [i for i in range(len(unique))
            if not inside(unique[i], np.delete(unique, i, axis=0))]
    return unique[keep]


def _farthest_points(points: np.ndarray, k: int) -> np.ndarray:
    center = points.mean(axis=0)
    scale = np.where(points.std(axis=0) > 0, points.std(axis=0), 1.0)
    z = (points - center) / scale
    chosen = [int(np.argmax(np.linalg.norm(z, axis=1)))]
    while len(chosen) < k:
        d = np.min(np.linalg.norm(z[:, None, :] - z[None, chosen, :], axis=2), axis=1)
        chosen.append(int(np.argmax(d)))
    return points[sorted(chosen)]


def coefficient_polytope(estimates: np.ndarray, axis_slices: list[slice], *, kind: PolytopeKind = "hull",
                         max_vertices: int = 16) -> PolytopeFit:
    """Vertices covering parameter estimates (module documentation for the kinds and the reduction).

    Parameters
    ----------
    estimates : (S, P) array_like
        One coefficient vector per log or window.
    axis_slices : list of slice
        Where each axis's coefficients sit in ``P`` (the box is built per axis).
    kind : {"hull", "box"}
    max_vertices : int
        Cap on V (>= 1).

    Returns
    -------
    PolytopeFit
    """
    E = np.atleast_2d(np.asarray(estimates, dtype=float))
    if E.ndim != 2 or len(E) == 0 or not np.all(np.isfinite(E)):
        raise ValueError("estimates must be a non-empty (S, P) array of finite numbers")
    if kind not in ("hull", "box"):
        raise ValueError(f"kind must be 'hull' or 'box', got {kind!r}")
    if int(max_vertices) < 1:
        raise ValueError(f"max_vertices must be >= 1, got {max_vertices}")
    center = E.mean(axis=0)
    if kind == "hull":
        vertices = _extreme_points(E)
    else:
        corners = []
        for sl in axis_slices:
            lo, hi = E[:, sl].min(axis=0), E[:, sl].max(axis=0)
            corners.append(np.array([np.where(bits, hi, lo)
                                     for bits in itertools.product((False, True), repeat=len(lo))]))
        count = max(len(c) for c in corners)
        vertices = np.zeros((count, E.shape[1]))
        for sl, c in zip(axis_slices, corners, strict=True):
            vertices[:, sl] = c[np.arange(count) % len(c)]
        vertices = np.unique(vertices, axis=0)
    reduction, inflation = "", 1.0
    if len(vertices) > max_vertices:
        kept = _farthest_points(vertices, int(max_vertices))
        if len(kept) == 1:
            need = [0.0 if np.allclose(e, kept[0]) else float("inf") for e in E]
        else:
            need = [_scale_needed(e, center, kept) for e in E]
        inflation = max(1.0, max(need))
        if np.isfinite(inflation):
            total = len(vertices) if kind == "hull" else count
            vertices = center + inflation * (kept - center)
            reduction = (f"{len(kept)} of {total} vertices kept "
                         f"(farthest points), inflated {inflation:.3g}x about the centroid")
        else:  # the kept vertices do not span the estimates: an outer box or simplex does
            inflation = 1.0
            vertices, how = _outer(vertices, int(max_vertices))
            reduction = f"{how} of the {len(E)} estimates"
    def covers(points: np.ndarray, verts: np.ndarray) -> np.ndarray:
        verts = np.unique(verts, axis=0)
        if len(verts) == 1:
            return np.array([bool(np.allclose(e, verts[0])) for e in points])
        return np.array([inside(e, verts, tol=1e-7) for e in points])

    if kind == "box" and not reduction:  # the box's promise is per axis (the axes share the vertex index)
        covered = np.all([covers(E[:, sl], vertices[:, sl]) for sl in axis_slices], axis=0)
    else:
        covered = covers(E, vertices)
    return PolytopeFit(center, vertices, kind, covered, float(inflation), reduction)


_POINT = ("one point: the region has no extent (a noise-free fit), robust to nothing beyond declared "
          "variation")


def _principal(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre ``(P,)`` and orthonormal basis ``(P, r)`` of the directions in which ``points`` extend."""
    c = points.mean(axis=0)
    if len(points) < 2:
        return c, np.zeros((points.shape[1], 0))
    _, sv, vt = np.linalg.svd(points - c, full_matrices=False)
    scale = max(float(np.abs(points).max()), 1e-300)
    keep = sv > 1e-10 * scale * math.sqrt(len(points))
    return c, vt[keep].T


def _outer(points: np.ndarray, cap: int) -> tuple[np.ndarray, str]:
    """An outer polytope of ``points (N, P)`` with at most ``cap`` vertices: box or simplex in principal
    coordinates (module documentation)."""
    c, B = _principal(points)
    r = B.shape[1]
    if r == 0:
        return c[None], _POINT
    z = (points - c) @ B
    lo, hi = z.min(axis=0), z.max(axis=0)
    if 2 ** r <= cap:
        corners = np.array([np.where(bits, hi, lo) for bits in itertools.product((False, True), repeat=r)])
        how = f"box in principal coordinates ({r} of {points.shape[1]} directions; outer approximation)"
    elif r + 1 <= cap:
        corners = np.vstack([lo, lo + r * np.diag(hi - lo)])
        how = f"simplex around the box in principal coordinates ({r} directions; outer approximation)"
    else:
        raise ValueError(f"a cap of {cap} vertices cannot hold a region of {r} dimensions: at least "
                         f"{r + 1} are needed")
    return c + corners @ B.T, how


def _hull_indices(points: np.ndarray) -> np.ndarray | None:
    """Sorted indices of the extreme points of ``points (N, P)``, found in their principal coordinates (so
    that a flat set has a hull too); None when qhull fails on a nearly flat set."""
    from scipy import spatial

    c, B = _principal(points)
    r = B.shape[1]
    if r == 0:
        return np.array([0])
    z = (points - c) @ B
    if r == 1:
        return np.unique([int(np.argmin(z[:, 0])), int(np.argmax(z[:, 0]))])
    try:
        return np.sort(spatial.ConvexHull(z).vertices)
    except spatial.QhullError:  # pragma: no cover - nearly flat sets the rank test let through
        return None


def _extreme(points: np.ndarray) -> np.ndarray:
    """The extreme points of ``points (N, P)`` (all of them when the hull cannot be computed)."""
    idx = _hull_indices(points)
    return points if idx is None else points[idx]


def _extreme_or_outer(points: np.ndarray, cap: int, kind: str) -> tuple[np.ndarray, str]:
    """The convex hull's vertices of ``points`` if ``kind == "hull"`` and they fit the cap, else
    :func:`_outer`."""
    if kind == "hull":
        c, B = _principal(points)
        if B.shape[1] == 0:
            return c[None], _POINT
        idx = _hull_indices(points)
        if idx is not None and len(idx) <= cap:
            return points[idx], "hull (exact)"
    return _outer(points, cap)


def _plausible(theta: np.ndarray, order: int, dt: float) -> bool:
    a = theta[:order]
    radius = float(np.max(np.abs(np.roots(np.r_[1.0, -a]))))
    return bool(_stable(theta, order) and radius <= math.exp(-dt / TAU_MAX_S)
                and static_gain(theta, order) > 0)


def _declared(theta: np.ndarray, order: int, dt: float, gain_mult: float, tau_mult: float) -> np.ndarray:
    """``theta`` with the static gain times ``gain_mult`` and the time constants times ``tau_mult``."""
    a, b = theta[:order], theta[order:]
    if tau_mult != 1.0:
        z = np.roots(np.r_[1.0, -a]).astype(complex)
        with np.errstate(divide="ignore"):
            s = np.log(z) / dt
        z_new = np.exp(s * dt / tau_mult)  # z^(1 / tau_mult)
        a_new = -np.real(np.poly(z_new))[1:]
        gain = static_gain(theta, order)
        # keep the numerator's shape, scale it back to the static gain
        b = b * (gain * (1.0 - a_new.sum()) / b.sum()) if b.sum() != 0 else b
        a = a_new
    return np.r_[a, gain_mult * b]


def physical(theta: np.ndarray, order: int, dt: float) -> np.ndarray:
    """Coordinates of a plausible loop in which its confidence region is built (module documentation).

    ``(ln alpha_0, [ln alpha_1,] ln gain, [atanh(b2 / b1)])``: ``s^order + alpha_1 s + alpha_0`` is the
    continuous-time denominator whose poles ``s = ln(z) / dt`` map to the discrete ones (``alpha_0 = 1 / tau``
    for order 1, ``wn^2`` and ``2 zeta wn`` for order 2). Any real vector maps back to a stable model with a
    positive gain (:func:`coefficients`); nan where ``theta`` has a pole on the negative real axis.
    """
    a, b = theta[:order], theta[order:]
    z = np.roots(np.r_[1.0, -a]).astype(complex)
    with np.errstate(divide="ignore", invalid="ignore"):
        sp = np.log(z) / dt
        gain = static_gain(theta, order)
        if order == 1:
            return np.array([np.log(-sp[0].real), np.log(gain)])
        alpha0, alpha1 = float((sp[0] * sp[1]).real), float(-(sp[0] + sp[1]).real)
        if abs((sp[0] * sp[1]).imag) > 1e-9 * max(abs(alpha0), 1e-300):  # a negative real pole
            return np.full(4, np.nan)
        return np.array([np.log(alpha0), np.log(alpha1), np.log(gain), np.arctanh(b[1] / b[0])])


def coefficients(phi: np.ndarray, order: int, dt: float) -> np.ndarray:
    """The coefficients ``theta`` of :func:`physical` coordinates ``phi``."""
    if order == 1:
        a = math.exp(-dt * math.exp(phi[0]))
        return np.array([a, math.exp(phi[1]) * (1.0 - a)])
    alpha0, alpha1 = math.exp(phi[0]), math.exp(phi[1])
    sp = np.roots([1.0, alpha1, alpha0]).astype(complex)
    z = np.exp(sp * dt)
    a1, a2 = float((z[0] + z[1]).real), float(-(z[0] * z[1]).real)
    r = math.tanh(float(np.clip(phi[3], -10.0, 10.0)))
    b1 = math.exp(phi[2]) * (1.0 - a1 - a2) / (1.0 + r)
    return np.array([a1, a2, b1, r * b1])


def _box_corners(centre: np.ndarray, cov: np.ndarray, confidence: float,
                 max_sd: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """Corners of the box ``centre + U W^(1/2) z``, ``|z_i| <= h``, over the eigenvectors ``U`` of ``cov``
    whose standard deviation is at most ``max_sd`` (the others held at ``centre``), holding the
    coordinates along them of a Gaussian ``N(centre, cov)`` with probability ``confidence``:
    ``(2^r, P)``, and the standard deviations of the directions held (largest first)."""
    from scipy import stats

    w, U = np.linalg.eigh(0.5 * (cov + cov.T))
    sd = np.sqrt(np.clip(w, 0.0, None))
    boxed = sd <= max_sd
    r = int(boxed.sum())
    if r == 0:
        return centre[None].copy(), np.sort(sd)[::-1]
    h = float(stats.norm.ppf(0.5 * (1.0 + confidence ** (1.0 / r))))
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=r)))
    return centre + h * signs @ (U[:, boxed] * sd[boxed]).T, np.sort(sd[~boxed])[::-1]


def _region_corners(theta: np.ndarray, cov: np.ndarray, order: int, dt: float,
                    confidence: float) -> tuple[np.ndarray, str]:
    """The corners of an estimate's confidence box, mapped to the coefficients (module documentation), and
    what was held for want of resolution ("" when nothing).

    Built in :func:`physical` coordinates (covariance by first-order propagation); for order 2 the
    numerator's shape is held at its estimate (the box is over the other three), and so is every direction
    whose standard deviation exceeds :data:`UNRESOLVED_SD`. In the coefficients themselves when those
    coordinates are not defined.
    """
    phi0 = physical(theta, order, dt)
    P = len(theta)
    J = np.empty((P, P))
    ok = bool(np.all(np.isfinite(phi0)))
    for i in range(P if ok else 0):
        step = 1e-7 * max(1.0, abs(theta[i]))
        e = np.zeros(P)
        e[i] = step
        J[:, i] = (physical(theta + e, order, dt) - physical(theta - e, order, dt)) / (2 * step)
    ok = ok and bool(np.all(np.isfinite(J)))
    if ok:
        M = J @ cov @ J.T
        k = 2 if order == 1 else 3  # ln alpha_0, [ln alpha_1,] ln gain
        boxed, held = _box_corners(phi0[:k], M[:k, :k], confidence, UNRESOLVED_SD)
        corners = np.column_stack([boxed, np.tile(phi0[k:], (len(boxed), 1))])
        with np.errstate(over="ignore", invalid="ignore"):
            out = np.array([coefficients(c, order, dt) for c in corners])
        if np.all(np.isfinite(out)):
            if not len(held):
                return out, ""
            sd = ", ".join(f"{v:.2g}" for v in held)
            what = ("its point estimate only" if len(held) == k else
                    f"its region over the other {k - len(held)} of {k} directions")
            return out, (f"standard deviation {sd} of ln(alpha, gain) beyond {UNRESOLVED_SD:g}: "
                         f"{len(held)} direction(s) not resolved, held at the estimate; {what}")
    return _box_corners(theta, cov, confidence)[0], ""


def _physical_outer(region: np.ndarray, extreme: np.ndarray, cap: int, order: int, dt: float,
                    fallback: tuple[np.ndarray, str]) -> tuple[np.ndarray, str]:
    """:func:`_outer` in :func:`physical` coordinates, mapped to the coefficients and inflated about its
    centre until it holds every one of ``region``'s extreme points ``extreme`` (checked by linear
    programs); ``fallback``
    (the outer polytope in the coefficients) when the coordinates are not defined or 20 inflations of 15 %
    do not suffice."""
    phi = np.array([physical(p, order, dt) for p in region])
    if not np.all(np.isfinite(phi)):
        return fallback
    corners, how = _outer(phi, cap)
    centre = phi.mean(axis=0)
    for k in range(21):
        grow = 1.15 ** k
        with np.errstate(over="ignore", invalid="ignore"):
            verts = np.array([coefficients(centre + grow * (c - centre), order, dt) for c in corners])
        if not np.all(np.isfinite(verts)):
            break
        if all(inside(p, verts, tol=1e-9) for p in extreme):
            label = how.replace("principal coordinates", "principal coordinates of (ln alpha, ln gain)")
            return verts, label + (f", inflated {grow:.3g}x to hold every point" if k else "")
    return fallback


def _clip(verts: np.ndarray, nom: np.ndarray, order: int, dt: float) -> tuple[np.ndarray, int, float]:
    """Pull each implausible vertex toward ``nom`` to the farthest plausible point (bisection); the
    vertices, how many were pulled and the least fraction of their distance kept."""
    bad, least = 0, 1.0
    for i, v in enumerate(verts):
        if _plausible(v, order, dt):
            continue
        lo_s, hi_s = 0.0, 1.0
        for _ in range(40):
            mid = 0.5 * (lo_s + hi_s)
            lo_s, hi_s = (mid, hi_s) if _plausible(nom + mid * (v - nom), order, dt) else (lo_s, mid)
        verts[i] = nom + lo_s * (v - nom)
        bad += 1
        least = min(least, lo_s)
    return verts, bad, least


def _spread(verts: np.ndarray, order: int, dt: float) -> float:
    """Size of a vertex set as the designer sees it: ranges of ln gain and ln time constant, summed."""
    g = np.log([max(static_gain(v, order), 1e-300) for v in verts])
    t = np.log([min(max(time_constant_s(v, order, dt), 1e-300), 1e300) for v in verts])
    return float(np.ptp(g) + np.ptp(t))


def _supporting_scale(kept: np.ndarray, points: np.ndarray, centre: np.ndarray) -> np.ndarray | None:
    """Per kept vertex ``kept (V, P)``, the factor ``s_i >= 1`` (shape ``(V,)``) by which it is moved away
    from ``centre (P,)`` so that the moved vertices hold every one of ``points (M, P)``; None when the kept
    vertices do not span the points. ``centre`` must lie in the kept vertices' hull (the points' centroid
    does whenever every point's linear program below is feasible).

    A point ``p`` needs the whole set scaled by ``s_p = min sum(mu)`` over ``mu >= 0`` with
    ``p - c = sum_i mu_i (v_i - c)`` (a linear program). Scaling only the vertices in the support of that
    ``mu`` by at least ``s_p`` already holds ``p``: ``p - c = sum_i (mu_i / s_i) s_i (v_i - c)`` with
    ``sum_i mu_i / s_i <= 1``, and ``c`` stays inside. Moving a vertex outward never loses a point (the
    old vertex is a convex combination of ``c`` and the moved one), so one pass over the points, each
    vertex taking the largest ``s_p`` of the points it supports, holds them all, with no vertex moved
    farther than uniform inflation would move it.
    """
    scale = np.ones(len(kept))
    for p in points:
        need, mu = _support(p, centre, kept)
        if mu is None:
            return None
        if need > 1.0:
            used = mu > 1e-12 * max(1.0, float(mu.max()))
            scale[used] = np.maximum(scale[used], need * (1.0 + 1e-9))
    return scale


def _scaled_hull(extreme: np.ndarray, cap: int) -> tuple[np.ndarray | None, str]:
    """``cap`` of a region's extreme points ``extreme (N, P)``, ``N > cap`` (farthest-point selection),
    each moved away from their centroid by the least factor that, with the others, holds every point
    (:func:`_supporting_scale`); None when they do not span the region."""
    kept = _farthest_points(extreme, cap)
    centre = extreme.mean(axis=0)  # inside the hull, so that the kept points span every direction from it
    scale = _supporting_scale(kept, extreme, centre)
    if scale is None:
        return None, ""
    moved = int(np.sum(scale > 1.0))
    return centre + scale[:, None] * (kept - centre), (
        f"{cap} of the hull's {len(extreme)} vertices (farthest points), {moved} of them moved out from "
        f"their centroid by at most {scale.max():.3g}x to hold every point (outer approximation)")


def _check_range(name: str, rng: tuple[float, float]) -> tuple[float, float]:
    lo, hi = (float(v) for v in rng)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= 1 <= hi):
        raise ValueError(f"{name} must be LOW,HIGH multipliers with 0 < LOW <= 1 <= HIGH, got {rng}")
    return lo, hi


def confidence_polytope(estimates: Sequence[np.ndarray], covariances: Sequence[np.ndarray],
                        orders: Sequence[int], *, dt: float, confidence: float = 0.95,
                        kind: PolytopeKind = "hull", max_vertices: int = 16,
                        gain_range: tuple[float, float] = (1.0, 1.0),
                        tau_range: tuple[float, float] = (1.0, 1.0),
                        nominal: Sequence[np.ndarray] | None = None,
                        method: str = "covariance of the fit",
                        names: Sequence[str] | None = None,
                        labels: Sequence[Sequence[str]] | None = None) -> PolytopeFit:
    """Vertices covering the confidence regions of per-axis estimates plus declared variation.

    Module documentation for the construction.

    Parameters
    ----------
    estimates : sequence of (S_a, P_a) array_like
        Per axis, its estimates' coefficients (``P_a = 2 order``), one row per log or window (``S_a >= 1``).
    covariances : sequence of (S_a, P_a, P_a) array_like
        Their covariances.
    orders : sequence of int
        Per axis, 1 or 2.
    dt : float
        Sample time, s.
    confidence : float
        Per-axis probability, in (0, 1), that an estimate's region holds the true coefficients.
    kind : {"hull", "box"}
    max_vertices : int
        Cap on V (at least ``1 + P_a`` for every axis).
    gain_range, tau_range : (low, high)
        Declared multipliers of the static gain and of the time constants, ``0 < low <= 1 <= high``.
    nominal : sequence of (P_a,) array_like, optional
        Per axis, the nominal coefficients (default: the estimates' centroid); also covered.
    method : str
        How the covariances were obtained (for the description).
    names : sequence of str, optional
        Axis names for the description (default: ``axis 0``, ``axis 1``, ...).
    labels : sequence of sequence of str, optional
        Per axis, a name for each estimate (its log or window) for the description (default:
        ``estimate 1``, ``estimate 2``, ...).

    Returns
    -------
    PolytopeFit
        ``nominal`` and ``vertices`` with the axes side by side; ``covered`` per estimate of every axis,
        axis after axis.

    Raises
    ------
    ValueError
        Bad shapes or options; an estimate or nominal that is not a plausible velocity loop.
    """
    if kind not in ("hull", "box"):
        raise ValueError(f"kind must be 'hull' or 'box', got {kind!r}")
    if not 0.0 < float(confidence) < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if int(max_vertices) < 1:
        raise ValueError(f"max_vertices must be >= 1, got {max_vertices}")
    g_lo, g_hi = _check_range("gain_range", gain_range)
    t_lo, t_hi = _check_range("tau_range", tau_range)
    if not (len(estimates) == len(covariances) == len(orders)) or not orders:
        raise ValueError("need estimates, covariances and an order for every axis, and at least one axis")
    cap = int(max_vertices)
    gains = (g_lo, g_hi) if g_lo < g_hi else (1.0,)
    taus = tuple(np.geomspace(t_lo, t_hi, 5)) if t_lo < t_hi else (1.0,)
    per_axis, nominals, construction, clips, covered, counts, unresolved = [], [], {}, [], [], [], []
    n_regions = n_points = 0
    labels_axis = list(names) if names is not None else [f"axis {i}" for i in range(len(orders))]
    for a, (E, C, order) in enumerate(zip(estimates, covariances, orders, strict=True)):
        P = 2 * int(order)
        E = np.atleast_2d(np.asarray(E, dtype=float))
        C = np.asarray(C, dtype=float).reshape(len(E), P, P) if np.size(C) == len(E) * P * P else None
        if E.shape[1] != P or C is None or not (np.all(np.isfinite(E)) and np.all(np.isfinite(C))):
            raise ValueError(f"{labels_axis[a]}: estimates must be (S, {P}) and covariances (S, {P}, {P}), "
                             "finite")
        nom = E.mean(axis=0) if nominal is None else np.asarray(nominal[a], dtype=float)
        for th in (*E, nom):
            if not _plausible(th, int(order), dt):
                raise ValueError(f"{labels_axis[a]}: estimate {np.round(th, 6).tolist()} is not a plausible "
                                 "velocity loop")
        pts = [nom[None]]
        names_a = (list(labels[a]) if labels is not None and len(labels[a]) == len(E)
                   else [f"estimate {i + 1}" for i in range(len(E))])
        for th, cov, label in zip(E, C, names_a, strict=True):
            corners, held = _region_corners(th, cov, int(order), dt, float(confidence))
            pts.append(corners)
            if held:
                unresolved.append(f"{labels_axis[a]} {label}: {held}")
                n_points += held.endswith("point estimate only")
            n_regions += 1
        region = np.vstack(pts)
        if len(gains) > 1 or len(taus) > 1:
            region = np.array([_declared(p, int(order), dt, gm, tm) for p in region for gm in gains
                               for tm in taus])
        verts, how = _extreme_or_outer(region, cap, kind)
        if how.startswith(("box", "simplex")):  # over the cap: the best of the outer approximations
            extreme = _extreme(region)
            candidates = [(verts, how), _physical_outer(region, extreme, cap, int(order), dt,
                                                        fallback=(verts, how))]
            if kind == "hull" and len(extreme) > cap:
                candidates.append(_scaled_hull(extreme, cap))
            scored = []
            for cand, label in candidates:
                if cand is None:
                    continue
                clipped, n_bad, least = _clip(cand.copy(), nom, int(order), dt)
                lost = sum(not inside(p, clipped, tol=1e-7) for p in extreme)  # the clip can lose points
                scored.append(((lost, n_bad, _spread(clipped, int(order), dt)), clipped, label, n_bad, least))
            scored.sort(key=lambda t: t[0])
            _, verts, how, bad, scale_min = scored[0]
        else:
            verts, bad, scale_min = _clip(verts, nom, int(order), dt)
        if bad:
            clips.append(f"{labels_axis[a]}: {bad} of {len(verts)} vertices pulled toward the nominal (to "
                         f"{scale_min:.2f} of their distance at the least) to stay stable with a positive "
                         "gain")
        construction[a] = how
        per_axis.append(verts)
        nominals.append(nom)
        counts.append(len(E))
        covered.extend(inside(e, verts, tol=1e-7) if len(verts) > 1 else bool(np.allclose(e, verts[0]))
                       for e in E)
    V = max(len(v) for v in per_axis)
    vertices = np.hstack([v[np.arange(V) % len(v)] for v in per_axis])
    declared = []
    if len(gains) > 1:
        declared.append(f"declared gain x[{g_lo:g}, {g_hi:g}]")
    if len(taus) > 1:
        declared.append(f"declared time constant x[{t_lo:g}, {t_hi:g}]")
    n_est = sorted(set(counts))
    est = f"{n_est[0]}" if len(n_est) == 1 else f"{n_est[0]}-{n_est[-1]}"
    hows = [f"{labels_axis[a]}: {how}" for a, how in construction.items()]
    held = ""
    if unresolved:
        n_part = len(unresolved) - n_points
        held = (f" (not a confidence region for {len(unresolved)} of the {n_regions} estimate(s) of all axes,"
                f" whose covariance does not resolve every direction: "
                + ", ".join(p for p in (f"{n_part} over the resolved directions only" if n_part else "",
                                         f"{n_points} as the point estimate" if n_points else "") if p)
                + ")")
    description = (f"{100 * float(confidence):g} % confidence region (per axis) of {est} estimate(s) "
                   f"({method})" + held + "".join(f" plus {d}" for d in declared) + f"; V = {V} ("
                   + "; ".join(hows) + ")" + ("; clipped: " + "; ".join(clips) if clips else "")
                   + ("; not resolved: " + "; ".join(unresolved) if unresolved else ""))
    return PolytopeFit(np.concatenate(nominals), vertices, kind, np.array(covered, dtype=bool), 1.0,
                       "; ".join(hows), float(confidence), description, construction, "; ".join(clips),
                       tuple(unresolved))
