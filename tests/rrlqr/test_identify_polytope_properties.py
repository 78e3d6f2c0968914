"""The polytope of the estimates: what it covers, its vertex cap, its plausibility, on known inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from rrlqr.identify import (
    UNRESOLVED_SD,
    coefficient_polytope,
    confidence_polytope,
    inside,
    static_gain,
    time_constant_s,
)
from rrlqr.identify._polytope import physical

DT = 0.01


def _first_order(tau_s: float, gain: float) -> np.ndarray:
    a = math.exp(-DT / tau_s)
    return np.array([a, gain * (1.0 - a)])


def _hull_count(points: np.ndarray) -> int:
    """Number of vertices of the convex hull of 2-D points (monotone chain, independent of the module)."""
    pts = sorted({(float(x), float(y)) for x, y in points})

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return len(lower) + len(upper) - 2


# --- the estimates as points --------------------------------------------------------------------------------
def test_repeated_estimates_give_each_hull_vertex_once_and_cover_every_estimate():
    E = np.random.default_rng(1).uniform(size=(12, 2))
    repeated = np.vstack([E, E[:5], E[:2]])  # the same log read twice, say
    fit = coefficient_polytope(repeated, [slice(0, 2)], max_vertices=16)
    assert len(fit.vertices) == _hull_count(E)
    assert len(np.unique(fit.vertices, axis=0)) == len(fit.vertices)
    assert fit.coverage == 1.0 and fit.inflation == 1.0 and fit.reduction == ""


def test_box_corners_are_distinct_when_a_coefficient_does_not_vary():
    E = np.column_stack([np.linspace(0.9, 0.95, 5), np.full(5, 0.03)])
    fit = coefficient_polytope(E, [slice(0, 2)], kind="box")
    assert len(fit.vertices) == 2  # the box is a segment: two corners, each once
    np.testing.assert_allclose(fit.vertices.min(axis=0), E.min(axis=0))
    np.testing.assert_allclose(fit.vertices.max(axis=0), E.max(axis=0))
    assert fit.coverage == 1.0


def test_at_the_cap_the_hull_is_kept_exactly_and_over_it_reduced_to_the_cap():
    ang = 2 * np.pi * np.arange(5) / 5
    pentagon = np.column_stack([np.cos(ang), np.sin(ang)])
    E = np.vstack([pentagon, 0.1 * pentagon])  # five extreme points, five inside
    exact = coefficient_polytope(E, [slice(0, 2)], max_vertices=5)
    assert exact.reduction == "" and exact.inflation == 1.0 and len(exact.vertices) == 5
    reduced = coefficient_polytope(E, [slice(0, 2)], max_vertices=4)
    assert len(reduced.vertices) == 4 and reduced.coverage == 1.0 and reduced.inflation > 1.0
    assert reduced.reduction.startswith("4 of 5 vertices kept")


def test_a_reduced_elongated_set_is_inflated_about_as_much_as_a_square_around_a_circle():
    """Estimates on an ellipse a thousand times longer than wide, cut to 4 vertices: chosen in standardised
    coordinates they are a square around the (standardised) circle, which needs an inflation near sqrt 2."""
    ang = np.random.default_rng(0).uniform(0, 2 * np.pi, 60)
    E = np.column_stack([1e-3 * np.cos(ang), np.sin(ang)]) + np.array([0.97, 0.03])
    fit = coefficient_polytope(E, [slice(0, 2)], max_vertices=4)
    assert len(fit.vertices) == 4 and fit.coverage == 1.0
    assert 1.0 <= fit.inflation < 1.6
    assert all(inside(e, fit.vertices, tol=1e-9) for e in E)
    # the inflation is about the estimates' centroid: the centroid stays the polytope's
    np.testing.assert_allclose(fit.nominal, E.mean(axis=0))
    assert inside(E.mean(axis=0), fit.vertices)


def test_inside_holds_for_coordinates_of_any_magnitude():
    rng = np.random.default_rng(1)
    for scale in (1e-3, 1.0, 1e4, 1e8):
        V = rng.normal(size=(6, 3)) * scale + 5 * scale
        p = rng.dirichlet(np.ones(6)) @ V
        assert inside(p, V), scale
        assert not inside(V.max(axis=0) + 0.5 * scale, V), scale


# --- confidence regions -------------------------------------------------------------------------------------
def _cov(theta: np.ndarray, rel: float) -> np.ndarray:
    return np.diag((rel * np.abs(theta)) ** 2)


def test_a_region_whose_hull_fits_the_cap_exactly_is_the_hull():
    theta = _first_order(0.3, 0.9)
    poly = confidence_polytope([theta[None]], [_cov(theta, 1e-3)[None]], [1], dt=DT, max_vertices=4)
    assert len(poly.vertices) == 4 and poly.construction[0] == "hull (exact)"


def test_the_box_kind_is_a_box_even_when_the_hull_would_fit():
    theta = _first_order(0.3, 0.9)
    poly = confidence_polytope([theta[None]], [_cov(theta, 1e-3)[None]], [1], dt=DT, kind="box",
                               max_vertices=4)
    assert len(poly.vertices) == 4 and poly.construction[0].startswith("box")
    assert poly.covered.all()


def test_declared_time_constant_range_is_applied_one_way():
    tau, gain = 0.3, 0.9
    theta = _first_order(tau, gain)
    poly = confidence_polytope([theta[None]], [_cov(theta, 1e-7)[None]], [1], dt=DT,
                               tau_range=(1.0, 1.5), gain_range=(1.0, 1.2))
    taus = [time_constant_s(v, 1, DT) for v in poly.vertices]
    gains = [static_gain(v, 1) for v in poly.vertices]
    assert min(taus) == pytest.approx(tau, rel=1e-3) and max(taus) == pytest.approx(1.5 * tau, rel=1e-3)
    assert min(gains) == pytest.approx(gain, rel=1e-3) and max(gains) == pytest.approx(1.2 * gain, rel=1e-3)


@pytest.mark.parametrize("option", ["gain_range", "tau_range"])
def test_declared_ranges_must_hold_the_estimate_itself(option):
    theta = _first_order(0.3, 0.9)
    with pytest.raises(ValueError, match=option):
        confidence_polytope([theta[None]], [_cov(theta, 1e-3)[None]], [1], dt=DT, **{option: (1.1, 1.3)})


@pytest.mark.parametrize("theta, why", [
    (_first_order(30.0, 0.9), "slower than the slowest plausible loop"),
    (_first_order(0.3, -0.9), "a negative static gain"),
])
def test_an_estimate_that_is_no_velocity_loop_is_refused(theta, why):
    with pytest.raises(ValueError, match="not a plausible velocity loop"):
        confidence_polytope([theta[None]], [_cov(theta, 1e-3)[None]], [1], dt=DT, names=["vn"])


def test_a_second_order_region_spans_the_gain_uncertainty():
    """Order 2: the region is boxed over the denominator and the gain, so the vertices' static gains spread
    around the estimate's by about h sigma of the gain (first-order propagation)."""
    s = complex(-0.5 * 3.0, 3.0 * math.sqrt(1 - 0.25))
    z = np.exp(s * DT)
    a = np.array([2 * z.real, -abs(z) ** 2])
    theta = np.r_[a, 1.0 * (1 - a.sum()), 0.0]
    # a 2 % standard deviation of the numerator's first coefficient is a 2 % one of the gain
    cov = np.diag([1e-12, 1e-12, (0.02 * theta[2]) ** 2, 1e-16])
    poly = confidence_polytope([theta[None]], [cov[None]], [2], dt=DT, confidence=0.95)
    g = np.array([static_gain(v, 2) for v in poly.vertices])
    h = float(stats.norm.ppf(0.5 * (1 + 0.95 ** (1 / 3))))  # three boxed coordinates at 95 % jointly
    assert g.min() == pytest.approx(1 - 0.02 * h, rel=0.01)
    assert g.max() == pytest.approx(1 + 0.02 * h, rel=0.01)


def test_axes_with_different_vertex_counts_keep_every_vertex_of_each():
    t1 = _first_order(0.3, 0.9)
    s = complex(-0.6 * 4.0, 4.0 * math.sqrt(1 - 0.36))
    z = np.exp(s * DT)
    a = np.array([2 * z.real, -abs(z) ** 2])
    t2 = np.r_[a, 1.1 * (1 - a.sum()), 0.0]
    c1, c2 = _cov(t1, 1e-3), np.diag([1e-10, 1e-10, (0.01 * t2[2]) ** 2, 1e-14])
    both = confidence_polytope([t1[None], t2[None]], [c1[None], c2[None]], [1, 2], dt=DT)
    for sl, (t, c, order) in ((slice(0, 2), (t1, c1, 1)), (slice(2, 6), (t2, c2, 2))):
        alone = confidence_polytope([t[None]], [c[None]], [order], dt=DT)
        np.testing.assert_allclose(np.unique(both.vertices[:, sl], axis=0), np.unique(alone.vertices, axis=0))
    assert len(both.vertices) == max(len(np.unique(both.vertices[:, sl], axis=0))
                                     for sl in (slice(0, 2), slice(2, 6)))


def test_an_implausible_vertex_is_pulled_only_to_the_edge_of_plausibility():
    """A slow, poorly determined loop: its region crosses the unit circle. The vertices outside are pulled
    toward the nominal to the farthest plausible point: a step further is implausible, and none collapses
    onto the nominal (the polytope keeps the plausible part of the region)."""
    from rrlqr.identify._polytope import _plausible

    a = math.exp(-DT / 15.0)
    theta = np.array([a, 1.0 * (1 - a)])
    # relative standard deviations of 30 % of 1 - a and of b: every direction resolved (UNRESOLVED_SD), the
    # region reaching time constants beyond the plausible ones
    cov = np.diag([(0.3 * (1 - a)) ** 2, (0.3 * (1 - a)) ** 2])
    poly = confidence_polytope([theta[None]], [cov[None]], [1], dt=DT, names=["vd"])
    assert poly.clipped and not poly.unresolved
    at_edge = 0
    for v in poly.vertices:
        assert _plausible(v, 1, DT) and np.linalg.norm(v - poly.nominal) > 1e-9
        at_edge += not _plausible(poly.nominal + 1.01 * (v - poly.nominal), 1, DT)
    assert at_edge >= 1


# --- estimates whose covariance does not resolve every direction --------------------------------------------
def _cov_in_physical(theta: np.ndarray, sd: tuple[float, float]) -> np.ndarray:
    """The coefficients' covariance of a first-order estimate whose :func:`physical` coordinates
    ``(ln alpha_0, ln gain)`` have independent standard deviations ``sd`` (inverse Jacobian)."""
    J = np.empty((2, 2))
    for i in range(2):
        e = np.zeros(2)
        e[i] = 1e-8
        J[:, i] = (physical(theta + e, 1, DT) - physical(theta - e, 1, DT)) / 2e-8
    Ji = np.linalg.inv(J)
    return Ji @ np.diag(np.square(sd)) @ Ji.T


def _good_and_one_unresolved(sd_bad: tuple[float, float]):
    good = [_first_order(tau, gain) for tau, gain in ((0.50, 1.10), (0.55, 1.15), (0.60, 1.12))]
    good_cov = [_cov_in_physical(t, (0.03, 0.02)) for t in good]
    bad = _first_order(0.80, 1.25)
    E = np.array([*good, bad])
    C = np.array([*good_cov, _cov_in_physical(bad, sd_bad)])
    labels = ["log a", "log b", "log c", "log d"]
    return E, C, labels, bad


def test_an_unresolved_direction_is_held_and_the_polytope_stays_near_the_good_estimates():
    """One estimate of four with a time constant the data do not resolve (a relative standard deviation of
    its pole beyond the bound): its region is drawn over the gain only, at its time constant, so that the
    polytope's time constants stay within the good estimates' regions and that estimate's own; its gain is
    still covered at the stated level; the description and ``unresolved`` name it."""
    E, C, labels, bad = _good_and_one_unresolved((4 * UNRESOLVED_SD, 0.02))
    poly = confidence_polytope([E], [C], [1], dt=DT, confidence=0.95, names=["vn"], labels=[labels])
    alone = confidence_polytope([E[:3]], [C[:3]], [1], dt=DT, confidence=0.95, nominal=[poly.nominal])
    taus = [time_constant_s(v, 1, DT) for v in poly.vertices]
    good_taus = [time_constant_s(v, 1, DT) for v in alone.vertices]
    tau_bad = time_constant_s(bad, 1, DT)
    assert min(taus) >= min(min(good_taus), tau_bad) * (1 - 1e-6)
    assert max(taus) <= max(max(good_taus), tau_bad) * (1 + 1e-6)
    # the resolved direction of the unresolved estimate: its gain band at 95 % (one boxed direction)
    h = float(stats.norm.ppf(0.975))
    g = [static_gain(v, 1) for v in poly.vertices]
    assert min(g) <= static_gain(bad, 1) * math.exp(-h * 0.02) * (1 + 1e-6)
    assert max(g) >= static_gain(bad, 1) * math.exp(h * 0.02) * (1 - 1e-6)
    assert poly.covered.all()
    assert len(poly.unresolved) == 1 and poly.unresolved[0].startswith("vn log d:")
    assert "not resolved: vn log d" in poly.description
    assert "not a confidence region for 1 of the 4" in poly.description


def test_without_the_bound_the_unresolved_region_would_swamp_the_others(monkeypatch):
    """The reason for the bound: boxed, the unresolved direction stretches the time constants by a factor
    of about exp(h sigma) (clipped only by plausibility), far beyond the estimates."""
    from rrlqr.identify import _polytope

    E, C, labels, _ = _good_and_one_unresolved((4 * UNRESOLVED_SD, 0.02))
    held = confidence_polytope([E], [C], [1], dt=DT, labels=[labels])
    monkeypatch.setattr(_polytope, "UNRESOLVED_SD", math.inf)
    boxed = confidence_polytope([E], [C], [1], dt=DT, labels=[labels])

    def tau_span(p):
        taus = [time_constant_s(v, 1, DT) for v in p.vertices]
        return max(taus) / min(taus)

    span = [tau_span(held), tau_span(boxed)]
    assert span[1] > 5 * span[0]
    assert not boxed.unresolved and "not resolved" not in boxed.description


def test_an_estimate_with_no_resolved_direction_contributes_its_point():
    E, C, labels, bad = _good_and_one_unresolved((4 * UNRESOLVED_SD, 4 * UNRESOLVED_SD))
    poly = confidence_polytope([E], [C], [1], dt=DT, labels=[labels])
    assert inside(bad, poly.vertices, tol=1e-7)
    assert len(poly.unresolved) == 1 and "point estimate only" in poly.unresolved[0]
    assert "1 as the point estimate" in poly.description
    g = [static_gain(v, 1) for v in poly.vertices]
    assert max(g) <= static_gain(bad, 1) * (1 + 1e-6)  # the bad estimate's gain is the largest, as a point


def test_resolved_estimates_are_reported_as_before():
    E, C, labels, _ = _good_and_one_unresolved((0.03, 0.02))
    poly = confidence_polytope([E], [C], [1], dt=DT, labels=[labels])
    assert poly.unresolved == () and "not resolved" not in poly.description
    assert "not a confidence region" not in poly.description


def test_supporting_scale_holds_every_point_and_moves_no_vertex_beyond_uniform_inflation():
    from rrlqr.identify._polytope import _farthest_points, _scale_needed, _supporting_scale

    rng = np.random.default_rng(5)
    pts = rng.normal(size=(200, 3)) * np.array([1.0, 0.3, 2.0])
    kept = _farthest_points(pts, 8)
    centre = pts.mean(axis=0)
    scale = _supporting_scale(kept, pts, centre)
    uniform = max(1.0, max(_scale_needed(p, centre, kept) for p in pts))
    moved = centre + scale[:, None] * (kept - centre)
    assert all(inside(p, moved, tol=1e-9) for p in pts)
    assert np.all(scale >= 1.0) and scale.max() <= uniform * (1 + 1e-6)
    assert np.sum(scale < uniform * (1 - 1e-6)) > 0  # some vertices stay nearer than uniform inflation
    # kept vertices that do not span the points: no scale
    flat = np.column_stack([kept[:, :2], np.zeros(len(kept))])
    assert _supporting_scale(flat, pts, centre) is None


def _second_order_estimates(count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Second-order loops (natural frequency 2-5 rad/s, damping 0.6-1.2, gain 0.7-1.4) with covariances
    of a few per cent in the physical coordinates, mapped to the coefficients."""
    from rrlqr.identify._polytope import coefficients

    rng = np.random.default_rng(seed)
    E, C = [], []
    for _ in range(count):
        wn, zeta = rng.uniform(2, 5), rng.uniform(0.6, 1.2)
        g, r = rng.uniform(0.7, 1.4), rng.uniform(0.2, 0.8)
        phi = np.array([math.log(wn * wn), math.log(2 * zeta * wn), math.log(g), math.atanh(r)])
        J = np.empty((4, 4))
        for i in range(4):
            e = np.zeros(4)
            e[i] = 1e-6
            J[:, i] = (coefficients(phi + e, 2, DT) - coefficients(phi - e, 2, DT)) / 2e-6
        E.append(coefficients(phi, 2, DT))
        C.append(J @ np.diag([0.05, 0.05, 0.03, 0.1]) ** 2 @ J.T)
    return np.array(E), np.array(C)


@pytest.mark.parametrize("cap", [16, 32])
def test_over_the_cap_every_regions_point_is_held_by_plausible_vertices(cap):
    from rrlqr.identify._polytope import _plausible, _region_corners

    E, C = _second_order_estimates(20, seed=2)
    exact = confidence_polytope([E], [C], [2], dt=DT, max_vertices=1000)
    assert exact.construction[0] == "hull (exact)" and len(exact.vertices) > cap
    fit = confidence_polytope([E], [C], [2], dt=DT, max_vertices=cap)
    assert len(fit.vertices) <= cap and "outer approximation" in fit.construction[0]
    points = np.vstack([_region_corners(th, c, 2, DT, 0.95)[0] for th, c in zip(E, C, strict=True)])
    assert all(inside(p, fit.vertices, tol=1e-7) for p in points)
    assert all(_plausible(v, 2, DT) for v in fit.vertices)
