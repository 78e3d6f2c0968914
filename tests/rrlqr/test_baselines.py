"""LMI baselines, the quadratic-stability certificate, the shared margin search and ``rrlqr compare``."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import scipy.linalg as sla

from rrlqr import PolytopicModel, Weights, design, examples
from rrlqr._stability import robustness_margin, spectral_radius

pytest.importorskip("cvxpy")

from rrlqr import _baselines as bl
from rrlqr._cli_compare import hinf_channel, register


def _random_stabilizable(seed: int, n: int = 3, m: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    F0 = rng.normal(size=(n, n))
    F0 *= 1.3 / max(abs(np.linalg.eigvals(F0)))  # open-loop unstable
    G0 = rng.normal(size=(n, m))
    assert np.linalg.matrix_rank(np.hstack([np.linalg.matrix_power(F0, k) @ G0 for k in range(n)])) == n
    return F0, G0


def _collapsed(seed: int, V: int = 3) -> PolytopicModel:
    """A polytope with V vertices, every perturbation zero: a single known system."""
    F0, G0 = _random_stabilizable(seed)
    n, m = G0.shape
    return PolytopicModel(F0, G0, [np.zeros((n, n))] * V, [np.zeros((n, m))] * V)


def _hinf_norm(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, points: int = 4001) -> float:
    """H-infinity norm of ``C (zI - A)^-1 B + D`` on a frequency grid (a lower bound of the true norm)."""
    n = A.shape[0]
    best = 0.0
    for w in np.linspace(0.0, np.pi, points):
        T = C @ np.linalg.solve(np.exp(1j * w) * np.eye(n) - A, B) + D
        best = max(best, float(np.linalg.svd(T, compute_uv=False)[0]))
    return best


# --- a polytope that collapses to a point: every method must stabilize it --------------------------------
@pytest.mark.parametrize("seed", [0, 1])
def test_collapsed_polytope_every_method_stabilizes(seed: int) -> None:
    model = _collapsed(seed)
    n, m = model.n, model.m
    weights = Weights.identity(n, m)
    lqr = bl.lqr_nominal(model, weights)
    P = sla.solve_discrete_are(model.F0, model.G0, np.eye(n), np.eye(m))
    K_dare = -np.linalg.solve(np.eye(m) + model.G0.T @ P @ model.G0, model.G0.T @ P @ model.F0)
    assert lqr.status == "optimal"
    np.testing.assert_allclose(lqr.K, K_dare, rtol=1e-12, atol=1e-12)
    chan = hinf_channel("cost", model, weights)
    results = [lqr, bl.quadratic_stabilization(model), bl.extended_lmi(model),
               bl.hinf_extended(model, **chan)]
    for r in results:
        assert r.status == "optimal", r.detail
        assert r.K.shape == (m, n)
        assert spectral_radius(model, r.K) < 1.0
        cert = bl.quadratic_certificate(model, r.K)  # one system: Schur stable <=> quadratically stable
        assert cert.certified and cert.rate_bound < 1.0


def test_hinf_on_a_point_matches_the_closed_loop_norm() -> None:
    # For a single system the extended condition is equivalent to the bounded real lemma (de Oliveira et
    # al., 2002): the minimized gamma bounds the closed-loop norm from above and is attained up to the
    # solver's accuracy.
    model = _collapsed(2, V=1)
    chan = hinf_channel("cost", model, Weights.identity(model.n, model.m))
    r = bl.hinf_extended(model, **chan)
    assert r.status == "optimal"
    Acl = model.F0 + model.G0 @ r.K
    Dw = np.zeros((chan["Cz"].shape[0], model.n))
    norm = _hinf_norm(Acl, chan["Bw"], chan["Cz"] + chan["Dz"] @ r.K, Dw)
    assert norm <= r.gamma * (1 + 1e-6)
    assert norm >= 0.99 * r.gamma
    # A bound below the optimum is infeasible, one above it feasible.
    assert bl.hinf_extended(model, **chan, gamma=0.9 * r.gamma).status == "infeasible"
    assert bl.hinf_extended(model, **chan, gamma=1.1 * r.gamma).status == "optimal"


# --- polytopes that no static gain can stabilize: every method must say so -------------------------------
def _unstabilizable_models() -> list[PolytopicModel]:
    # (a) No input at all and an unstable F0: x+ = 1.5 x whatever u.
    a = PolytopicModel(1.5 * np.eye(2), np.zeros((2, 1)), [np.zeros((2, 2))] * 2, [np.zeros((2, 1))] * 2)
    # (b) Opposite-sign input gains: x+ = 2 x + b u with b in [-0.8, 1.2] (G0 = 0.2, G_i = +-1). The point
    # alpha = (0.4, 0.6) has b = 0, where the closed loop is 2 for every K, so no static gain stabilizes
    # the polytope even for frozen alpha (the nominal pair (2, 0.2) is stabilizable, so the LQR exists).
    b = PolytopicModel([[2.0]], [[0.2]], [[[0.0]], [[0.0]]], [[[1.0]], [[-1.0]]])
    return [a, b]


@pytest.mark.parametrize("case", [0, 1])
def test_unstabilizable_polytope_every_method_says_so(case: int) -> None:
    model = _unstabilizable_models()[case]
    weights = Weights.identity(model.n, model.m)
    lqr = bl.lqr_nominal(model, weights)
    if case == 0:
        assert lqr.status == "infeasible" and lqr.K is None
    else:
        assert lqr.status == "optimal"
        assert spectral_radius(model, lqr.K, points=1001) >= 1.0
    chan = hinf_channel("state", model, weights)
    for r in (bl.quadratic_stabilization(model), bl.extended_lmi(model), bl.hinf_extended(model, **chan),
              bl.hinf_extended(model, **chan, gamma=100.0)):
        assert r.status == "infeasible", r.detail
        assert r.K is None
    cert = bl.quadratic_certificate(model, np.zeros((model.m, model.n)))
    assert not cert.certified and cert.P is None and cert.rate_bound == np.inf


# --- the certificate: quadratic stability vs stability for frozen alpha ----------------------------------
def _switching(c: float) -> PolytopicModel:
    """Vertices A1 = [[0, c], [0, 0]] and A2 = [[0, 0], [c, 0]], no input effect (G = 0), K = 0.

    Frozen alpha: F(alpha) = [[0, a c], [(1 - a) c, 0]] has eigenvalues +-c sqrt(a (1 - a)), at most c/2.
    Switching: A1 A2 = diag(c^2, 0), so alternating the vertices multiplies x_1 by c^2 every two steps.
    For c = 1.5 every frozen point is Schur (radius 0.75) but the switched system diverges, so no common
    quadratic Lyapunov function exists (one would prove stability under arbitrary switching). For c = 0.9,
    ||A_i||_2 = 0.9 < 1 and P = I is a certificate.
    """
    A1 = np.array([[0.0, c], [0.0, 0.0]])
    A2 = A1.T.copy()
    F0 = 0.5 * (A1 + A2)
    return PolytopicModel(F0, np.zeros((2, 1)), [A1 - F0, A2 - F0], [np.zeros((2, 1))] * 2)


def test_certificate_rejects_frozen_only_stability() -> None:
    model = _switching(1.5)
    K = np.zeros((1, 2))
    assert spectral_radius(model, K, points=2001) == pytest.approx(0.75, abs=1e-6)
    x = np.array([0.0, 1.0])
    for k in range(20):  # the alternating sequence diverges
        x = model.closed_loop(K, np.eye(2)[k % 2]) @ x
    assert np.linalg.norm(x) > 1e3
    cert = bl.quadratic_certificate(model, K)
    assert not cert.certified and cert.status == "infeasible"


def test_certificate_accepts_a_contraction() -> None:
    model = _switching(0.9)
    cert = bl.quadratic_certificate(model, np.zeros((1, 2)))
    assert cert.certified and cert.status == "optimal"
    # P = I gives t = 1 - 0.81, so the optimum is at least that and the rate bound at most 0.9.
    assert cert.margin >= 0.19 - 1e-6
    assert cert.rate_bound <= 0.9 + 1e-6
    Acl = model.vertex_closed_loops(np.zeros((1, 2)))
    for A in Acl:
        assert np.linalg.eigvalsh(cert.P - A.T @ cert.P @ A).min() > 0


def test_certificate_rate_of_a_scaled_identity() -> None:
    model = PolytopicModel(0.5 * np.eye(3), np.zeros((3, 1)), [np.zeros((3, 3))], [np.zeros((3, 1))])
    cert = bl.quadratic_certificate(model, np.zeros((1, 3)))
    assert cert.rate_bound == pytest.approx(0.5, abs=1e-6)


# --- validation ------------------------------------------------------------------------------------------
def test_bad_inputs_raise_value_error() -> None:
    model = _collapsed(0)
    with pytest.raises(ValueError, match="solver"):
        bl.quadratic_stabilization(model, solver="MOSEK")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="Bw"):
        bl.hinf_extended(model, Bw=np.eye(2), Cz=np.eye(3), Dz=np.zeros((3, 1)))
    with pytest.raises(ValueError, match="Dz"):
        bl.hinf_extended(model, Bw=np.eye(3), Cz=np.eye(3), Dz=np.zeros((2, 1)))
    with pytest.raises(ValueError, match="gamma"):
        bl.hinf_extended(model, Bw=np.eye(3), Cz=np.eye(3), Dz=np.zeros((3, 1)), gamma=-1.0)
    with pytest.raises(ValueError, match="method"):
        bl.designer("lqr", model)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="K must have shape"):
        bl.quadratic_certificate(model, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="design_fn"):
        robustness_margin(model)


# --- the shared margin search ----------------------------------------------------------------------------
def test_margin_search_with_a_design_callable_matches_the_default() -> None:
    ex = examples.paper1()
    kw = dict(form="block", mu=1.2e15, beta=1.2, method="dare")
    ref = robustness_margin(ex.model, ex.weights, rho_max=3.0, **kw)
    via = robustness_margin(ex.model, rho_max=3.0,
                            design_fn=lambda rho: design(ex.model.scaled(rho), ex.weights, **kw).K)
    assert ref.rho_bar == via.rho_bar == pytest.approx(1.913, abs=1e-3)  # Table 1
    np.testing.assert_allclose(ref.K, via.K)
    assert spectral_radius(ex.model.scaled(ref.rho_bar), ref.K) < 1.0


@pytest.mark.slow
def test_example1_lmi_margins() -> None:
    # Measured independently before this code existed (plain cvxpy scripts, three digits): quadratic
    # stabilization about 0.784, extended LMI about 2.31. Bisection tolerance 1e-4; eps from 1e-6 to 1e-9
    # moves the quadratic limit by < 1e-3 here, so 2e-3 (quadratic) and 1e-2 (extended, quoted to two
    # decimals) cover rounding and the eps effect.
    model = examples.paper1().model
    res = {}
    for meth in ("quadratic", "extended"):
        d = bl.designer(meth, model)
        res[meth] = robustness_margin(model, design_fn=lambda rho, d=d: d(rho).K, rho_max=3.0,
                                      rho_step=0.05, tol=1e-4)
    assert res["quadratic"].rho_bar == pytest.approx(0.784, abs=2e-3)
    assert res["extended"].rho_bar == pytest.approx(2.31, abs=1e-2)
    # The quadratic-stabilization gain is certified for time-varying alpha at its own limit.
    q = res["quadratic"]
    assert bl.quadratic_certificate(model.scaled(q.rho_bar), q.K).certified
    # The LMIs are infeasible just past the limits.
    assert bl.designer("quadratic", model)(q.rho_unstable + 0.01).status == "infeasible"
    assert bl.designer("extended", model)(res["extended"].rho_unstable + 0.01).status == "infeasible"


@pytest.mark.slow
def test_example1_hinf_margin_depends_on_gamma() -> None:
    ex = examples.paper1()
    chan = hinf_channel("cost", ex.model, ex.weights)
    g0 = bl.hinf_extended(ex.model.scaled(0.0), **chan).gamma
    margins = []
    for factor in (1.5, 5.0):
        d = bl.designer("hinf", ex.model, **chan, gamma=factor * g0)
        margins.append(robustness_margin(ex.model, design_fn=lambda rho, d=d: d(rho).K, rho_max=3.0,
                                         rho_step=0.05, tol=1e-3).rho_bar)
    assert margins[0] < margins[1] < 2.32  # a looser bound buys robustness, up to the extended LMI's limit


# --- rrlqr compare ---------------------------------------------------------------------------------------
def _run_compare(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    sub = p.add_subparsers()
    register(sub)
    args = p.parse_args(["compare", *argv])
    return args.func(args)


def _model_file(tmp_path) -> str:
    F0, G0 = _random_stabilizable(3, n=2)
    F = [(0.1 * np.eye(2)).tolist(), (-0.1 * np.eye(2)).tolist()]
    data = {"F0": F0.tolist(), "G0": G0.tolist(), "F": F,
            "G": [[[0.05], [0.0]], [[-0.05], [0.0]]], "Q": np.eye(2).tolist(), "R": [[1.0]], "mu": 1e6,
            "name": "tiny"}
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(data))
    return str(path)


def test_compare_cli_json_and_plot(tmp_path, capsys) -> None:
    path = _model_file(tmp_path)
    plot = tmp_path / "eig.png"
    code = _run_compare(["--model", path, "--format", "json", "--rho-max", "1.0", "--rho-step", "0.25",
                         "--lmi-step", "0.5", "--lmi-tol", "0.1", "--repeat", "1", "--at", "0.5", "1.0",
                         "--hinf-gamma", "min", "2x", "--plot", str(plot), "--no-progress"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    names = [r["method"] for r in out["rows"]]
    assert names[:5] == ["regulator (closed)", "regulator (block)", "nominal LQR", "quadratic stabilization",
                         "extended LMI"]
    assert len(names) == 7
    for r in out["rows"]:
        assert 0.0 <= r["rho_bar"] <= 1.0 and "rho_bar_tv" in r and r["design_time_ms"] > 0
        assert set(r["max_abs_eig_at"]) == {"0.5", "1"}
    assert plot.stat().st_size > 0


def test_compare_cli_bad_input(tmp_path) -> None:
    path = _model_file(tmp_path)
    with pytest.raises(ValueError, match="--hinf-gamma"):
        _run_compare(["--model", path, "--hinf-gamma", "big", "--no-progress"])
    with pytest.raises(ValueError, match="--rho-step"):
        _run_compare(["--model", path, "--rho-step", "-1", "--no-progress"])
    with pytest.raises(ValueError, match="cannot read"):
        _run_compare(["--model", str(tmp_path / "missing.json"), "--no-progress"])
