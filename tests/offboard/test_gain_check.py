"""Before arming: a gain that is not Schur stable or is below the margins is refused; the margins are shown.

Issue 16, items 3 and 5: ``offboard fly --gain`` flew a gain of spectral radius 1.0006, a one-model polytope
was called robust, and a design without position feedback said nothing.
"""

import asyncio
import json
import socket
import sys

import numpy as np
import pytest

from offboard import check_gain, declares_uncertainty
from offboard.cli import main
from rrlqr import Weights, design, model_digest, simplex_samples, spectral_radius
from rrlqr.vehicles import VehicleModel, px4
from sitl_mock import MockConfig, MockVehicle

VEHICLE = px4()
K = design(VEHICLE.model, VEHICLE.weights, form="closed", mu=VEHICLE.mu, method="doubling").K
#: px4's former, untuned settings: a stable gain with margins whose position feedback is weaker than the
#: nominal LQR's with the same weights (vd 2.9 against 6.2 1/s), what the feedback warnings are for
WEAK_WEIGHTS = Weights(np.diag([1.0] * 4 + [40.0] * 4) * VEHICLE.dt, np.eye(4) * VEHICLE.dt, np.eye(8))
K_WEAK = design(VEHICLE.model, WEAK_WEIGHTS, form="closed", mu=1.0, method="doubling").K
SHORT = ["--fast", "--quiet", "--period", "4", "--size-x", "0.5", "--size-y", "0.25", "--stale-after", "1"]


def _gain_file(path, K, **extra):
    path.write_text(json.dumps({"K": np.asarray(K).tolist(), "dt": VEHICLE.dt, "model": "px4",
                                "model_sha256": model_digest(VEHICLE.model), **extra}))
    return path


def _model_file(path, F, G, **extra):
    m, w = VEHICLE.model, VEHICLE.weights
    path.write_text(json.dumps({"F0": m.F0.tolist(), "G0": m.G0.tolist(), "F": np.asarray(F).tolist(),
                                "G": np.asarray(G).tolist(), "Q": w.Q.tolist(), "R": w.R.tolist(), "mu": 1.0,
                                "dt": m.dt, "name": path.stem, **extra}))
    return path


def _greedy_gain():
    """Velocity feedback 0.4 times the nominal deadbeat (-a/b per axis) and 0.5 1/s on the positions."""
    m = VEHICLE.model
    a, b = np.diag(m.F0)[:4], np.diag(m.G0[:4])
    G = np.zeros((4, 8))
    G[:, :4] = -0.4 * np.diag(a / b)
    G[:, 4:] = -0.5 * np.eye(4)
    return G


def _delayed_radius(model, K, d):
    """Largest |eigenvalue| over simplex samples of x+ = F x + G u_{k-d}, u = K x (built here)."""
    n, m = model.n, model.m
    worst = 0.0
    for alpha in simplex_samples(model.V):
        F = model.F0 + np.tensordot(alpha, model.F, 1)
        G = model.G0 + np.tensordot(alpha, model.G, 1)
        A = np.zeros((n + d * m, n + d * m))
        A[:n, :n] = F if d else F + G @ K
        if d:
            A[:n, n + (d - 1) * m:] = G
            A[n:n + m, :n] = K
            for j in range(1, d):
                A[n + j * m:n + (j + 1) * m, n + (j - 1) * m:n + j * m] = np.eye(m)
        worst = max(worst, float(np.abs(np.linalg.eigvals(A)).max()))
    return worst


@pytest.fixture
def no_mock(monkeypatch):
    """The embedded mock must not start: a call is recorded and fails the flight."""
    calls = []

    async def refuse(*args, **kwargs):
        calls.append(args)
        raise AssertionError("the embedded mock was started")

    monkeypatch.setattr("offboard.cli.start_embedded_mock", refuse)
    return calls


def _run(capsys, argv):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


async def run_cli(*argv, timeout_s=60):
    pipe = asyncio.subprocess.PIPE
    proc = await asyncio.create_subprocess_exec(sys.executable, "-m", "offboard", *argv, stdout=pipe,
                                                stderr=pipe)
    out, err = await asyncio.wait_for(proc.communicate(), timeout_s)
    return proc.returncode, out.decode(), err.decode()


def _silent_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_minus_k_is_refused_naming_the_worst_vertex_and_no_mock_starts(tmp_path, capsys, no_mock):
    gain = _gain_file(tmp_path / "minus_k.json", -K)
    code, out, err = _run(capsys, ["fly", *SHORT, "--gain", str(gain)])
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    m = VEHICLE.model
    vertex = [float(np.abs(np.linalg.eigvals(m.F0 + m.F[i] + (m.G0 + m.G[i]) @ -K)).max()) for i in range(4)]
    worst = int(np.argmax(vertex))
    assert vertex[worst] > 1.0 and vertex[worst] == pytest.approx(spectral_radius(m, -K), abs=1e-12)
    assert lines[0].startswith(f"offboard: error: the gain from {gain} may not fly: closed loop not Schur "
                               f"stable: spectral radius {vertex[worst]:.4f} at vertex {worst + 1} of 4")
    assert "--allow-unsafe-gain" in lines[0]
    assert no_mock == []


async def test_a_refused_gain_sends_nothing_to_an_external_vehicle(tmp_path):
    gain = _gain_file(tmp_path / "minus_k.json", -K)
    unstable = np.zeros((4, 8, 8))
    unstable[0, 0, 0] = 1.02 - VEHICLE.model.F0[0, 0]  # vertex 1: a velocity loop that diverges on its own
    model = _model_file(tmp_path / "diverging.json", unstable, np.zeros((4, 8, 4)))
    cfg = MockConfig(url="udpin://127.0.0.1:0", model=VEHICLE, rate_hz=100.0, speed="realtime")
    async with MockVehicle(cfg) as mock:
        url = f"udpout://127.0.0.1:{mock.address[1]}"
        fly = await run_cli("fly", "--url", url, "--quiet", "--gain", str(gain))
        excite = await run_cli("excite", "--url", url, "--quiet", "--model", str(model))
        await asyncio.sleep(0.3)
        counters = mock.counters
    for code, out, err in (fly, excite):
        assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert "spectral radius" in fly[2] and "at vertex" in fly[2]
    # the position hold cannot hold it: (z - a)(z - 1) + b k dt has a root product a + b k dt > 1
    assert excite[2].startswith("offboard: error: the excitation's position hold (hover, 1 1/s) may not fly: "
                                "closed loop not Schur stable") and "at vertex 1 of 4" in excite[2]
    assert counters["rx_datagrams"] == 0 and counters["commands"] == 0 and counters["setpoints"] == 0


def test_a_stable_gain_below_the_delay_margin_is_refused_until_the_requirement_allows_it(tmp_path, capsys):
    greedy = _greedy_gain()
    radii = [_delayed_radius(VEHICLE.model, greedy, d) for d in (0, 1, 2)]
    assert radii[0] < 1 and radii[1] < 1 <= radii[2]  # stable, survives one extra period, not two
    gain = _gain_file(tmp_path / "greedy.json", greedy)
    code, out, err = _run(capsys, ["fly", *SHORT, "--gain", str(gain)])
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert "may not fly: delay margin 1 control period(s) below 2 (20 ms)" in err
    assert "gain margin" not in err  # the only failure
    code, out, err = _run(capsys, ["fly", *SHORT, "--gain", str(gain), "--delay-margin", "1", "--json"])
    assert code == 0, err
    s = json.loads(out)
    margins = s["margins"]
    assert margins["delay_margin_steps"] == 1 and margins["delay_margin_s"] == pytest.approx(0.01)
    assert margins["requirements"] == {"gain_margin": 2.0, "delay_margin_steps": 1, "sensitivity_peak": None}
    assert margins["passed"] and not margins["overridden"] and margins["failures"] == []
    assert margins["stable"] and margins["spectral_radius"] == pytest.approx(radii[0], abs=1e-9)
    assert margins["gain_margin"] >= 2 and margins["describe"].startswith("spectral radius")
    assert s["safety_check"].startswith("passed") and s["completed"]
    assert "warning" not in err  # the gain file names no weights: nothing said about its position feedback


async def test_a_single_model_is_never_called_robust(tmp_path):
    m = VEHICLE.model
    covers = "3 excitation flights of one airframe, 20 s per axis"
    one = _model_file(tmp_path / "one.json", m.F[:1], m.G[:1],
                      identification={"polytope": {"kind": "hull", "covers": covers, "confidence": 0.9}})
    code, out, err = await run_cli("fly", "--url", f"udpout://127.0.0.1:{_silent_port()}", "--quiet",
                                   "--connect-timeout", "1", "--model", str(one))
    assert code == 4, err  # nobody answers: the pre-flight summary was printed, nothing else happened
    assert (f"  polytope: a single model (no uncertainty declared): stable on the nominal model only, robust "
            f"to nothing; it covers: {covers}; confidence 0.9") in out.splitlines()
    assert "every vertex" not in out and "worst at the nominal model (V = 1)" in out
    warning = [line for line in err.splitlines() if "declares no uncertainty" in line]
    assert len(warning) == 1 and warning[0].startswith("offboard: warning: model 'one'")
    assert "robust to nothing" in warning[0]


def test_identical_vertices_declare_no_uncertainty_either():
    m = VEHICLE.model
    assert declares_uncertainty(m)
    flat = VehicleModel("flat", type(m)(m.F0, m.G0, np.zeros_like(m.F), np.zeros_like(m.G), dt=m.dt),
                        VEHICLE.weights, "closed", 1.0, None, "m/s", np.ones(4), "no uncertainty")
    assert not declares_uncertainty(flat.model)
    check = check_gain(flat, K)
    assert check.passed and not check.uncertain and check.vertices == 4
    assert check.polytope_text().startswith("4 identical vertices (no uncertainty declared): stable on the "
                                            "nominal model only, robust to nothing")
    assert any("declares no uncertainty" in w for w in check.warnings)
    # with the weights, the feedback warnings of rrlqr come along; without, nothing is said about them
    assert any("position feedback" in w for w in check_gain(VEHICLE, K_WEAK, weights=WEAK_WEIGHTS).warnings)
    assert check_gain(VEHICLE, K_WEAK).warnings == ()
    assert not any("position feedback" in w  # the tuned default is not weak
                   for w in check_gain(VEHICLE, K, weights=VEHICLE.weights).warnings)


async def test_the_preflight_shows_the_margins_and_the_feedback_warnings_of_a_gain_file_that_says_its_weights(
        tmp_path):
    w = WEAK_WEIGHTS
    said = _gain_file(tmp_path / "said.json", K_WEAK, Q=w.Q.tolist(), R=w.R.tolist(), mu=1.0)
    silent = _gain_file(tmp_path / "silent.json", K_WEAK)
    results = []
    for gain in (said, silent):
        results.append(await run_cli("fly", "--url", f"udpout://127.0.0.1:{_silent_port()}", "--quiet",
                                     "--connect-timeout", "1", "--gain", str(gain)))
    (code, out, err), (code2, out2, err2) = results
    assert code == code2 == 4
    for text in (out, out2):
        margins = next(line for line in text.splitlines() if line.startswith("  margins: "))
        assert f"spectral radius {spectral_radius(VEHICLE.model, K_WEAK):.4f} (worst at vertex" in margins
        assert "gain margin" in margins and "delay margin" in margins and "sensitivity peak" in margins
        assert "  polytope: 4 vertices; stability and margins checked on every vertex and sample" in text
        assert "  safety check: passed (gain margin >= 2, delay margin >= 2 period(s))" in text
    weak = [line for line in err.splitlines() if line.startswith("offboard: warning: position feedback on ")]
    assert weak and "the nominal LQR's" in weak[0]
    assert "warning" not in err2


async def test_excite_shows_its_margins_before_an_external_flight():
    code, out, err = await run_cli("excite", "--url", f"udpout://127.0.0.1:{_silent_port()}", "--quiet",
                                   "--connect-timeout", "1", "--axes", "north")
    assert code == 4, err
    lines = out.splitlines()
    assert lines[0] == "pre-flight summary (nothing sent yet):"
    hold = "  position hold: 1 1/s on every position; the excited axis 0.3 1/s within 1 m of the hover point"
    assert any(line.startswith(hold) for line in lines)
    assert any(line.startswith("  margins: spectral radius") for line in lines)
    assert "  safety check: passed (gain margin >= 2, delay margin >= 2 period(s))" in lines
    assert any(line.startswith("  excitation: prbs, 0.5 per axis for 20 s on vn") for line in lines)


@pytest.mark.parametrize("command", ["fly", "excite"])
@pytest.mark.parametrize(("option", "value"), [("--gain-margin", "0.5"), ("--gain-margin", "nan"),
                                               ("--delay-margin", "-1")])
def test_bad_requirements_are_one_line_exit_2(capsys, no_mock, command, option, value):
    code, out, err = _run(capsys, [command, "--fast", "--quiet", option, value])
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and option in err, err
    assert no_mock == []
