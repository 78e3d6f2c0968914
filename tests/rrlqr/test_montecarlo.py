"""Monte Carlo tracking study: known answers, independent computations, divergence, CLI."""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import warnings

import numpy as np
import pytest
import scipy.linalg as sla

from rrlqr import PolytopicModel, design, examples
from rrlqr._cli_montecarlo import register
from rrlqr._montecarlo import (
    PAPER_TABLE2,
    PAPER_X0,
    monte_carlo,
    paper_gains,
    paper_trajectory,
    paper_x0,
    reference_states,
)
from rrlqr._riccati import nominal_lqr
from rrlqr.vehicles import trajectory_states
from trajectories import Figure8, Hover

EX = examples.quadrotor()
K26 = np.array(examples.K_REF26_QUADROTOR)
HOVER = Hover(position_m=(0.0, 0.0, -1.0), duration_s=30.0)


def same_vertex_model(model: PolytopicModel) -> PolytopicModel:
    """Example 2 with both vertices equal to the first: uncertain in name, deterministic in fact."""
    return PolytopicModel(model.F0, model.G0, [model.F[0], model.F[0]], [model.G[0], model.G[0]], dt=model.dt)


# --- known answers ---------------------------------------------------------------------------------------
def test_zero_uncertainty_and_zero_initial_error_give_zero_error() -> None:
    traj = Figure8.from_mean_speed(mean_speed_m_s=1.0, amplitude_x_m=1.0, laps=3, ramp_s=0.0)
    res = monte_carlo(EX.model.nominal(), {"K26": K26}, trajectory=traj, x0=np.zeros(8), runs=7, steps=400,
                      seed=3)
    g = res["K26"]
    assert not g.diverged
    assert g.metrics.e_v_L2 == 0.0 and g.metrics.e_p_L2 == 0.0 and g.metrics.u_feedback_L2 == 0.0
    assert np.all(g.mean_e_v_norm == 0.0) and np.all(g.mean_e_p_norm == 0.0)
    # the command is then the feedforward alone
    uff = res.reference.feedforward[:400]
    assert g.metrics.u_L2 == pytest.approx(math.sqrt((uff**2).sum()), rel=1e-12)


def test_hover_reference_makes_the_uncertainty_act_only_on_the_error() -> None:
    # Example 2's vertices act on the velocity rows only, so with a hover reference d_k,i = 0.
    res = monte_carlo(EX.model, {"K26": K26}, trajectory=HOVER, x0=np.zeros(8), runs=5, steps=200, seed=0)
    assert res["K26"].metrics.e_v_L2 == 0.0 and res["K26"].metrics.u_L2 == 0.0


def test_metrics_match_an_independent_deterministic_simulation() -> None:
    # Zero uncertainty: every flight is x_k = (F0 + G0 K)^k x0; Table 2 definitions computed by hand.
    N, x0 = 600, paper_x0()
    A = EX.model.F0 + EX.model.G0 @ K26
    xs = np.empty((N, 8))
    x = x0.copy()
    for k in range(N):
        xs[k] = x
        x = A @ x
    ev, ep, eu = (np.linalg.norm(xs[:, :4], axis=1), np.linalg.norm(xs[:, 4:], axis=1),
                  np.linalg.norm(xs @ K26.T, axis=1))
    res = monte_carlo(EX.model.nominal(), {"K26": K26}, trajectory=HOVER, x0=x0, runs=3, steps=N, seed=0)
    m = res["K26"].metrics
    assert m.e_v_L2 == pytest.approx(math.sqrt((ev**2).sum()), rel=1e-12)
    assert m.sigma_v == pytest.approx(ev.std(), rel=1e-9)
    assert m.e_p_L2 == pytest.approx(math.sqrt((ep**2).sum()), rel=1e-12)
    assert m.sigma_p == pytest.approx(ep.std(), rel=1e-9)
    assert m.u_L2 == pytest.approx(math.sqrt((eu**2).sum()), rel=1e-12)
    assert m.e_v_L2_spread == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(res["K26"].mean_e_v_norm, ev, rtol=1e-12)


def test_error_coordinates_agree_with_an_absolute_simulation() -> None:
    # Both vertices equal: the uncertain model is deterministic, so the absolute-state closed loop
    # s_{k+1} = (F0 + F1) s + (G0 + G1) (u_ff + K (s - s_ref)) can be flown independently.
    model = same_vertex_model(EX.model)
    traj = paper_trajectory(duration_s=8.0)
    N, x0 = 800, paper_x0()
    ref = reference_states(traj, model=model, steps=N)
    F, G = model.F0 + model.F[0], model.G0 + model.G[0]
    s = ref.states[0] + x0
    ev = np.empty(N)
    pos = np.empty((N, 3))
    for k in range(N):
        e = s - ref.states[k]
        ev[k], pos[k] = np.linalg.norm(e[:4]), s[4:7]
        s = F @ s + G @ (ref.feedforward[k] + K26 @ e)
    for tv in (True, False):
        res = monte_carlo(model, {"K26": K26}, trajectory=traj, x0=x0, runs=4, steps=N, seed=1,
                          time_varying=tv)
        np.testing.assert_allclose(res["K26"].mean_e_v_norm, ev, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(res["K26"].first_flight_position_m, pos, atol=1e-10)


# --- divergence ------------------------------------------------------------------------------------------
def test_unstable_gain_is_reported_as_diverging_without_warnings() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = monte_carlo(EX.model, {"bad": -K26, "K26": K26}, runs=20, steps=3000, seed=0)
    bad = res["bad"]
    assert bad.diverged and bad.diverged_fraction == 1.0 and bad.metrics is None
    assert bad.mean_e_v_norm is None and 0 < bad.diverged_at_step < 200
    assert res.ratio("bad", "K26", "e_p_L2") is None
    good = res["K26"]
    assert not good.diverged and math.isfinite(good.metrics.e_p_L2)
    assert bad.summary()["diverged"] is True and "e_v_L2" not in bad.summary()


def test_huge_gain_overflows_quietly_and_diverges() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = monte_carlo(EX.model, {"huge": 1e150 * np.ones((4, 8))}, trajectory=HOVER, runs=3, steps=50)
    assert res["huge"].diverged and res["huge"].diverged_at_step == 1


def test_stable_gain_with_a_tight_limit_is_flagged() -> None:
    # a stable loop whose error stays above a (too tight) limit of 0.5 for the first steps is flagged too
    res = monte_carlo(EX.model, {"K26": K26}, trajectory=HOVER, x0=10 * paper_x0(), runs=10, steps=20,
                      divergence_limit=0.5)
    assert res["K26"].diverged


# --- seeding, noise and alpha ---------------------------------------------------------------------------
def test_seeded_and_common_random_numbers() -> None:
    kw = {"runs": 30, "steps": 300, "trajectory": paper_trajectory(duration_s=3.0)}
    a = monte_carlo(EX.model, {"K26": K26}, seed=5, **kw)
    b = monte_carlo(EX.model, {"K26": K26}, seed=5, **kw)
    c = monte_carlo(EX.model, {"K26": K26}, seed=6, **kw)
    assert a["K26"].metrics.e_p_L2 == b["K26"].metrics.e_p_L2
    assert a["K26"].metrics.e_p_L2 != c["K26"].metrics.e_p_L2
    # the same gain twice in one study sees the same random numbers
    d = monte_carlo(EX.model, {"x": K26, "y": K26}, seed=5, **kw)
    assert d["x"].metrics.e_v_L2 == d["y"].metrics.e_v_L2 == a["K26"].metrics.e_v_L2


def test_time_invariant_alpha_spreads_more_than_time_varying() -> None:
    # With alpha fixed per flight the flights differ persistently; with alpha redrawn every step they average.
    kw = {"runs": 200, "steps": 600, "trajectory": paper_trajectory(duration_s=6.0), "x0": np.zeros(8)}
    tv = monte_carlo(EX.model, {"K26": K26}, time_varying=True, **kw)["K26"].metrics
    ti = monte_carlo(EX.model, {"K26": K26}, time_varying=False, **kw)["K26"].metrics
    assert ti.e_v_L2_spread > 3.0 * tv.e_v_L2_spread


def test_noise_enters_and_scales() -> None:
    kw = {"trajectory": HOVER, "x0": np.zeros(8), "runs": 200, "steps": 400, "seed": 2}
    small = monte_carlo(EX.model.nominal(), {"K26": K26}, process_noise_std=1e-3, **kw)["K26"].metrics
    large = monte_carlo(EX.model.nominal(), {"K26": K26}, process_noise_std=2e-3, **kw)["K26"].metrics
    assert large.e_v_L2 == pytest.approx(2.0 * small.e_v_L2, rel=1e-12)  # linear system, same draws
    meas = monte_carlo(EX.model.nominal(), {"K26": K26}, measurement_noise_std=1e-3, **kw)["K26"].metrics
    assert meas.u_L2 > 0 and meas.e_v_L2 > 0


# --- reference, x0, gains --------------------------------------------------------------------------------
def test_reference_follows_the_trajectory_velocities() -> None:
    traj = paper_trajectory()
    ref = reference_states(traj, model=EX.model, steps=3000)
    r = trajectory_states(traj, ref.time_s)
    np.testing.assert_allclose(ref.states[:, :4], r[:, :4], atol=1e-12)
    assert 0.0 < ref.deviation_m < 0.01  # forward-Euler positions within a centimetre
    # nominal model driven by u_ff reproduces the reference exactly
    nxt = ref.states[:-1] @ EX.model.F0.T + ref.feedforward @ EX.model.G0.T
    np.testing.assert_allclose(nxt, ref.states[1:], atol=1e-12)


def test_paper_x0_and_trajectory() -> None:
    x0 = paper_x0()
    assert x0.shape == (8,) and x0[7] == 0.0 and tuple(x0[:7]) == PAPER_X0
    assert paper_x0(pad_index=4)[4] == 0.0 and paper_x0(pad_index=4)[6] == 0.01
    with pytest.raises(ValueError, match="pad_index"):
        paper_x0(pad_index=8)
    traj = paper_trajectory()
    w = 2 * math.pi * 0.5 / (6.097 * 0.4)  # the authors' group's formula
    assert traj.omega_rad_s == pytest.approx(w, rel=1e-4)
    assert traj.duration_s >= 30.0
    np.testing.assert_allclose(traj.sample(0.0).position_m[:2], 0.0)  # starts at the origin


def test_paper_gains() -> None:
    g = paper_gains(include_printed=True)
    assert set(g) == {"Theorem 1", "[26, Theorem 3]", "nominal LQR", "Theorem 1 (printed)"}
    assert np.abs(g["Theorem 1"] - examples.K_PAPER_QUADROTOR).max() < 1.0  # paper's printed K
    # the nominal LQR is the regulator of the collapsed polytope (closed form, Theorem 2)
    r = design(EX.model.nominal(), EX.weights, form="closed", mu=1e10, method="dare")
    np.testing.assert_allclose(g["nominal LQR"], r.K, rtol=1e-6, atol=1e-6)
    P = sla.solve_discrete_are(EX.model.F0, EX.model.G0, EX.weights.Q, EX.weights.R)
    A = EX.model.F0 + EX.model.G0 @ nominal_lqr(EX.model, EX.weights)
    np.testing.assert_allclose(A.T @ P @ A - P, -(EX.weights.Q + g["nominal LQR"].T @ EX.weights.R
                                                 @ g["nominal LQR"]), rtol=1e-6, atol=1e-6 * np.abs(P).max())


def test_transient_structure_of_table2() -> None:
    # Plain regulation from the paper's x0: L2 = sigma sqrt(N) to 1 %, the structure of the columns of the
    # paper's own Table 2 (docs/reproduction.md).
    N = 3000
    res = monte_carlo(EX.model, paper_gains(), trajectory=HOVER, runs=20, steps=N, seed=0)
    for g in res.gains:
        m = g.metrics
        assert m.sigma_v * math.sqrt(N) == pytest.approx(m.e_v_L2, rel=1e-2)
        assert m.e_v_L2 >= np.linalg.norm(paper_x0()[:4])  # the first sample alone
    p = PAPER_TABLE2["Theorem 1"]
    assert p[1] * math.sqrt(N) == pytest.approx(p[0], rel=2e-3)


@pytest.mark.parametrize(("kwargs", "word"), [
    ({"runs": 0}, "runs"), ({"steps": 0}, "steps"), ({"seed": -1}, "seed"),
    ({"gains": {"k": np.ones((8, 4))}}, "gain 'k'"), ({"gains": {}}, "gains"),
    ({"x0": np.ones(7)}, "x0"), ({"process_noise_std": -1.0}, "process_noise_std"),
    ({"measurement_noise_std": [1.0, 2.0]}, "measurement_noise_std"),
    ({"divergence_limit": 0.0}, "divergence_limit"),
    ({"trajectory": Figure8(period_s=3.0, frame="enu")}, "NED"),
])
def test_bad_input_is_rejected(kwargs, word) -> None:
    args = {"gains": {"K26": K26}, "runs": 2, "steps": 10} | kwargs
    gains = args.pop("gains")
    with pytest.raises(ValueError, match=word):
        monte_carlo(EX.model, gains, **args)


def test_model_with_another_layout_is_rejected() -> None:
    with pytest.raises(ValueError, match="8-state"):
        monte_carlo(examples.paper1().model, {"k": np.zeros((1, 4))}, runs=1, steps=1)


# --- CLI -------------------------------------------------------------------------------------------------
def cli(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    sub = p.add_subparsers()
    register(sub)
    args = p.parse_args(["montecarlo", "--no-progress", *argv])
    return args.func(args)


def test_cli_json(capsys) -> None:
    assert cli(["--runs", "5", "--steps", "300", "--format", "json", "--seed", "4"]) == 0
    rep = json.loads(capsys.readouterr().out)
    names = [g["name"] for g in rep["gains"]]
    assert names == ["Theorem 1", "[26, Theorem 3]", "nominal LQR"]
    assert rep["runs"] == 5 and rep["steps"] == 300 and rep["x0"] == paper_x0().tolist()
    assert rep["paper_ratio_regulator_over_ref26"]["e_p_L2"] == pytest.approx(0.80, abs=5e-3)
    assert rep["paper_ratio_regulator_over_ref26"]["e_v_L2"] == pytest.approx(1.03, abs=5e-3)
    r = rep["ratio_regulator_over_ref26"]["e_p_L2"]
    assert r == pytest.approx(rep["gains"][0]["e_p_L2"] / rep["gains"][1]["e_p_L2"])


def test_cli_text_gain_file_and_divergence(tmp_path, capsys) -> None:
    f = tmp_path / "unstable.json"
    f.write_text(json.dumps({"K": (-K26).tolist(), "dt": 0.01}))
    assert cli(["--runs", "3", "--steps", "300", "--gain", str(f), "--trajectory", "hover", "--at-rest",
                "--time-invariant"]) == 0
    out = capsys.readouterr().out
    assert "file unstable.json" in out and "DIVERGED: 100.0 % of the flights" in out
    assert "paper: Theorem 1" in out and "1.8996" in out
    assert "x0 = [0, 0, 0, 0, 0, 0.01, 0, 0]" in out  # at rest: the paper's velocity errors replaced by 0


def test_unexcited_loop_stays_at_zero_even_with_an_unstable_gain() -> None:
    # no initial error, no trajectory, no noise: nothing to amplify, the error is exactly 0 (not a divergence)
    res = monte_carlo(EX.model, {"bad": -K26}, trajectory=HOVER, x0=np.zeros(8), runs=3, steps=300)
    assert not res["bad"].diverged and res["bad"].metrics.e_p_L2 == 0.0


def test_cli_plots(tmp_path, capsys) -> None:
    assert cli(["--runs", "3", "--steps", "200", "--plot", str(tmp_path / "figs"), "--ramp", "1.0"]) == 0
    files = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert files == ["fig3_trajectory.png", "fig4_error_norms.png", "fig5_input_norms.png"]
    assert all((tmp_path / "figs" / n).stat().st_size > 1000 for n in files)


@pytest.mark.parametrize(("argv", "word"), [
    (["--x0", "1,2,3"], "--x0"), (["--x0", "abc"], "--x0"), (["--runs", "0"], "runs"),
    (["--amplitude", "0"], "--amplitude"), (["--ramp", "-1"], "--ramp"),
    (["--process-noise", "-1"], "--process-noise"), (["--gain", "/nonexistent/k.json"], "cannot read"),
])
def test_cli_bad_input_raises_value_error(argv, word) -> None:
    with pytest.raises(ValueError, match=word):
        cli(["--runs", "2", "--steps", "5", *argv])


def test_core_does_not_import_plotting_or_progress_at_import_time() -> None:
    code = ("import sys, rrlqr._montecarlo, rrlqr._cli_montecarlo; "
            "bad = [m for m in ('matplotlib', 'tqdm', 'asyncio', 'pymavlink') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
