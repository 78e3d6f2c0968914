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
every estimate back inside (one linear program per estimate). ``s`` is reported as ``inflation``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import optimize

__all__ = ["PolytopeFit", "coefficient_polytope", "inside"]

PolytopeKind = Literal["hull", "box"]


def inside(point: np.ndarray, vertices: np.ndarray, *, tol: float = 1e-9) -> bool:
    """Whether ``point (P,)`` is a convex combination of ``vertices (V, P)`` (linear feasibility)."""
    V = np.asarray(vertices, dtype=float)
    p = np.asarray(point, dtype=float)
    scale = max(1.0, float(np.abs(V).max(initial=0.0)))
    A_eq = np.vstack([V.T, np.ones((1, len(V)))])
    b_eq = np.concatenate([p, [1.0]])
    res = optimize.linprog(np.zeros(len(V)), A_eq=A_eq / scale, b_eq=b_eq / scale, bounds=(0, None),
                           method="highs")
    if res.status == 0:
        return bool(np.linalg.norm(A_eq @ res.x - b_eq) <= 1e-6 * scale + tol)
    return False


def _scale_needed(point: np.ndarray, center: np.ndarray, vertices: np.ndarray) -> float:
    """Smallest s with ``point`` in ``center + s (conv(vertices) - center)``; inf if no s does."""
    D = (vertices - center).T  # (P, V)
    r = point - center
    if np.linalg.norm(r) == 0:
        return 0.0
    res = optimize.linprog(np.ones(D.shape[1]), A_eq=D, b_eq=r, bounds=(0, None), method="highs")
    return float(res.fun) if res.status == 0 else float("inf")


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
    """

    nominal: np.ndarray
    vertices: np.ndarray
    kind: str
    covered: np.ndarray
    inflation: float
    reduction: str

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
        if not np.isfinite(inflation):
            # the kept vertices do not span the estimates: the centroid alone cannot be inflated into them
            raise ValueError(f"{len(vertices)} vertices cannot be reduced to {max_vertices} that cover the "
                             "estimates: raise the vertex cap")
        vertices = center + inflation * (kept - center)
        reduction = (f"{len(kept)} of {len(np.unique(E, axis=0)) if kind == 'hull' else count} vertices kept "
                     f"(farthest points), inflated {inflation:.3g}x about the centroid")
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
