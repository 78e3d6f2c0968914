"""Excite, identify, design, fly: the real PX4 log, the mock with a known polytope, other layouts."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from offboard.cli import main
from offboard.logs import read_csv_log, read_tlog
from rrlqr.identify import AxisStructure, realize

DATA = Path(__file__).resolve().parents[1] / "data"
ULOG = DATA / "sample_px4_events.ulg"
DT = 0.01

# The known polytope (not the built-in px4 one): per axis time constants and a box of multipliers and
# gains; its nominal is the centroid of the four vertices in the model's coefficients (a, b).
TAU_S = np.array([0.45, 0.35, 0.20, 0.30])
TAU_MULT = (0.8, 1.25)
GAINS = (0.85, 1.15)


def _truth_file(path: Path) -> dict:
    A, B = [], []
    for m in TAU_MULT:
        for k in GAINS:
            a = np.exp(-DT / (TAU_S * m))
            A.append(np.diag(a))
            B.append(np.diag(k * (1 - a)))
    A0, B0 = sum(A) / 4, sum(B) / 4
    Z = np.zeros((4, 4))
    F0 = np.block([[A0, Z], [DT * np.eye(4), np.eye(4)]])
    G0 = np.vstack([B0, Z])
    data = {"name": "truth", "dt": DT, "F0": F0.tolist(), "G0": G0.tolist(),
            "F": [np.block([[a - A0, Z], [Z, Z]]).tolist() for a in A],
            "G": [np.vstack([b - B0, Z]).tolist() for b in B],
            "Q": (np.diag([1.0] * 4 + [40.0] * 4) * DT).tolist(), "R": (np.eye(4) * DT).tolist()}
    path.write_text(json.dumps(data))
    a0, b0 = np.diag(A0), np.diag(B0)
    return {"gain": b0 / (1 - a0), "tau": -DT / np.log(a0)}


# Lockstep flights on a loaded machine: staleness is wall-clock time, so give it room (the flights' figures
# are in simulated time and do not depend on it).
_ROOM = ["--stale-after", "1.0"]


def _run(capsys, argv):
    if argv[0] in ("fly", "excite") and "--fast" in argv:
        argv = [*argv, *_ROOM]
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def _design_check(model_path: Path) -> None:
    """The gain ``rrlqr design`` computes from the model file's own settings keeps the default margins."""
    from rrlqr import design, load_model_file, require_margins
    from rrlqr.vehicles import vehicle_from_file

    mf, v = load_model_file(model_path), vehicle_from_file(model_path)
    K = design(v.model, v.weights, form=mf.form, mu=mf.mu).K
    require_margins(v.model, K)


def _refusal_line(err: str) -> str:
    """The error line of a refused identification (the refused-axis lines aside), exactly one."""
    errors = [line for line in err.splitlines() if line.startswith("offboard: error:")]
    assert len(errors) == 1, err
    return errors[0]


def test_real_px4_log_vertical_identified_horizontal_refused(capsys, tmp_path):
    model = tmp_path / "ulog.json"
    code, out, err = _run(capsys, ["identify", str(ULOG), "--format", "json", "--output", str(model)])
    ident = json.loads(out)["identification"]
    vd = ident["axes"]["vd"]
    with capsys.disabled():
        nom = vd["nominal"]
        print(f"\nPX4 SITL log, vertical: gain {nom['gain']:.3f} +- {nom['gain_sigma']:.3f}, "
              f"time constant {nom['time_constant_s']:.3f} s +- {nom['time_constant_sigma_s']:.3f}, "
              f"order {vd['order']}, delay {vd['delay_steps']}, "
              f"held-out simulation fit {vd['fit_percent']:.1f} % ({vd['samples']} samples); polytope "
              f"{ident['polytope']['covers']}; exit {code}: {err.splitlines()[-1]}")
    # the data's README measured a first-order output-error fit: gain about 0.74, time constant about 0.17 s
    assert vd["nominal"]["gain"] == pytest.approx(0.74, abs=0.03)
    assert vd["nominal"]["time_constant_s"] == pytest.approx(0.17, abs=0.02)
    assert vd["fit_percent"] > 40
    assert set(ident["refused"]) == {"vn", "ve", "yaw_rate"}
    refused = [line for line in err.splitlines() if "refused axis" in line]
    assert len(refused) == 3 and all("not excited" in line for line in refused)
    assert "resampled" in " ".join(ident["notes"])  # 10 Hz log: said so
    # one estimate gives the polytope of its confidence region, not a point
    assert ident["polytope"]["vertices"] > 1 and ident["polytope"]["covers"].startswith("95 % confidence")
    # whatever comes out designs a gain that keeps the margins, or the command refuses in one line
    if code == 0:
        _design_check(model)
    else:
        assert code == 2 and "model refused, not written" in _refusal_line(err) and not model.exists()
    # an explicit horizontal axis: one line naming it, exit 2
    code, out, err = _run(capsys, ["identify", str(ULOG), "--axes", "north"])
    assert code == 2 and "axis vn is not excited" in err and len(err.strip().splitlines()) == 1


def test_real_px4_log_in_windows_says_what_it_leaves_out(capsys, tmp_path):
    """The shipped log in four windows: no negative gain or bound-hitting estimate passes silently."""
    model = tmp_path / "ulog4.json"
    code, out, err = _run(capsys, ["identify", str(ULOG), "--windows", "4", "--format", "json", "--output",
                                   str(model)])
    payload = json.loads(out)
    ident = payload["identification"]
    vd = ident["axes"]["vd"]
    with capsys.disabled():
        print("\nPX4 SITL log, 4 windows: " + "; ".join(vd["left_out"]) + f"; kept {len(vd['estimates'])}: "
              + ", ".join(f"gain {e['gain']:.3f} +- {e['gain_sigma']:.3f}, tau {e['time_constant_s']:.3f} s"
                          for e in vd["estimates"]) + f"; exit {code}")
    for e in vd["estimates"]:  # the estimates kept are plausible loops
        assert e["gain"] > 0 and DT / 2 < e["time_constant_s"] < 20.0
        assert e["gain_sigma"] > 0 and e["time_constant_sigma_s"] > 0
    assert vd["left_out"] and all(any(word in why for word in ("not positive", "bound", "negative real"))
                                  for why in vd["left_out"])
    assert any("not positive" in n for n in ident["notes"])  # the negative-gain window, in the notes
    # the nominal is the fit on all the data, not the mean of the windows: it does not jump
    assert vd["nominal"]["gain"] == pytest.approx(0.74, abs=0.03)
    assert vd["nominal"]["time_constant_s"] == pytest.approx(0.17, abs=0.02)
    for g in vd["range"]["gain"]:  # the vertices are clipped to positive gains, and it is said
        assert g > 0
    if code == 0:
        _design_check(model)
        assert payload["design_check"]["spectral_radius"] < 1
    else:
        line = _refusal_line(err)
        assert code == 2 and "model refused, not written" in line and "may not fly" in line
        assert payload["design_check"]["refused"] and not model.exists()


def test_identify_options_are_checked(capsys):
    for argv, what in ((["--gain-range", "1.2,0.8"], "--gain-range"), (["--tau-range", "x"], "--tau-range"),
                       (["--confidence", "1"], "--confidence"), (["--vertex-cap", "4"], "--vertex-cap"),
                       (["--min-fit", "100"], "--min-fit")):
        code, _, err = _run(capsys, ["identify", str(ULOG), *argv])
        assert code == 2 and what in err and len(err.strip().splitlines()) == 1, (argv, err)


def test_missing_pyulog_is_a_one_line_error_with_exit_4(capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyulog", None)
    code, _, err = _run(capsys, ["identify", str(ULOG)])
    assert code == 4 and "pip install" in err and len(err.strip().splitlines()) == 1


def test_identify_says_what_comes_next(capsys, tmp_path):
    """Item 5: the next commands (valid for their parsers, the first one run), nothing written, 10 Hz."""
    import shlex

    from offboard.cli import build_parser as offboard_parser
    from offboard.logs import read_ulog
    from rrlqr import check_gain_for_model
    from rrlqr import load_gain as read_gain
    from rrlqr.cli import build_parser as rrlqr_parser
    from rrlqr.cli import main as rrlqr_main
    from rrlqr.vehicles import vehicle_from_file

    code, out, err = _run(capsys, ["identify", str(ULOG)])
    assert code == 0, err
    hints = [line for line in out.splitlines() if line.startswith("hint: ")]
    steps = [line.removeprefix("next: ").split("  (")[0] for line in out.splitlines()
             if line.startswith("next: ")]
    assert hints[0].startswith("hint: nothing written: add --output MODEL.json")
    log_hz = 1.0 / np.median(np.diff(read_ulog(ULOG).time_s))  # the log's own rate, read independently
    assert 5 < log_hz < 20
    slow = [h for h in hints if "is sampled at" in h]
    assert len(slow) == 1
    assert f"{ULOG.name} is sampled at {log_hz:.3g} Hz, the model runs at 100 Hz" in slow[0]
    for text in ("SDLOG_PROFILE", "logger_topics.txt", "vehicle_local_position 10", "trajectory_setpoint 10"):
        assert text in slow[0], text
    assert steps == ["rrlqr design --model MODEL.json --format json --output MODEL_gain.json",
                     "offboard fly --model MODEL.json --gain MODEL_gain.json --rate 100"]
    assert not any("largest delay tried" in h for h in hints)  # vd's delay is 0 of the 5 tried
    # written: the commands name the file; they parse, and the first one gives a gain that fits the model
    model = tmp_path / "px4 log.json"  # a name the shell must quote
    code, out, err = _run(capsys, ["identify", str(ULOG), "--format", "json", "--output", str(model)])
    assert code == 0, err
    payload = json.loads(out)
    assert not any(h.startswith("nothing written") for h in payload["hints"])
    design_argv, fly_argv = (shlex.split(c.split("  (")[0]) for c in payload["next"])
    assert design_argv[:2] == ["rrlqr", "design"] and fly_argv[:2] == ["offboard", "fly"]
    fly = offboard_parser().parse_args(fly_argv[1:])
    assert fly.model == str(model) and fly.rate == 100.0
    assert rrlqr_parser().parse_args(design_argv[1:]).model == model
    assert rrlqr_main(design_argv[1:]) == 0
    capsys.readouterr()
    check_gain_for_model(read_gain(fly.gain), vehicle_from_file(model).model, source=str(fly.gain))


def _delayed_log(path: Path, delay_steps: int, *, hz: float = 100.0, seconds: float = 40.0) -> Path:
    """Our CSV flight log of a vehicle whose vertical velocity answers a PRBS setpoint ``delay_steps``
    samples late (first order, tau 0.2 s, gain 0.9); the other axes at rest."""
    from offboard import LOG_COLUMNS

    dt = 1.0 / hz
    n = int(seconds * hz)
    rng = np.random.default_rng(4)
    sp = np.repeat(rng.choice([-0.5, 0.5], size=n // 40 + 1), 40)[:n]
    a = math.exp(-dt / 0.2)
    vd = np.zeros(n)
    for k in range(n - 1):
        vd[k + 1] = a * vd[k] + 0.9 * (1 - a) * (sp[k - delay_steps] if k >= delay_steps else 0.0)
    vd += rng.normal(0.0, 0.005, n)
    rows = [",".join(LOG_COLUMNS)]
    for k in range(n):
        row = dict.fromkeys(LOG_COLUMNS, "0")
        row.update(vehicle_time_s=f"{k * dt:.6f}", phase="track", mode="OFFBOARD", landed_state="IN_AIR",
                   event="", latency_ms="1.0", meas_vd_m_s=f"{vd[k]:.6f}", sp_vd_m_s=f"{sp[k]:.6f}",
                   meas_down_m=f"{-2.0 + dt * vd[:k].sum():.6f}")
        rows.append(",".join(row[c] for c in LOG_COLUMNS))
    path.write_text("\n".join(rows) + "\n")
    return path


def test_identify_notes_a_lag_the_max_delay_cannot_reach(capsys, tmp_path):
    """A loop 8 samples late, searched up to 3: the best fit sits at the bound, and it is said."""
    log = _delayed_log(tmp_path / "late.csv", 8, seconds=20.0)
    model = tmp_path / "late.json"
    argv = ["identify", str(log), "--axes", "down", "--max-order", "1", "--no-tune", "--format", "json",
            "--output", str(model)]
    code, out, err = _run(capsys, [*argv, "--max-delay", "0.03"])
    payload = json.loads(out)
    assert payload["identification"]["axes"]["vd"]["delay_steps"] == 3  # the bound, short of the true 8
    lag = [h for h in payload["hints"] if h.startswith("vd: the best held-out fit is at the largest delay")]
    assert len(lag) == 1, payload["hints"]
    assert "3 sample(s) (0.03 s, --max-delay)" in lag[0] and "try --max-delay 0.06" in lag[0]
    assert not any("is sampled at" in h for h in payload["hints"])  # a 100 Hz log: no hint to log faster
    assert code == 0, err
    assert payload["next"][0].startswith(f"rrlqr tune {model} --output {tmp_path / 'late_gain.json'}")
    # searched far enough: the true delay, and no note
    code, out, err = _run(capsys, [*argv, "--max-delay", "0.12"])
    payload = json.loads(out)
    assert payload["identification"]["axes"]["vd"]["delay_steps"] == 8
    assert not any("largest delay" in h for h in payload["hints"]), payload["hints"]
    code, _, err = _run(capsys, ["identify", str(log), "--max-delay", "0.5"])  # beyond what the fit can try
    assert code == 2 and "--max-delay must be at most 0.21 s" in err and err.count("\n") == 1


def test_the_plot_names_the_envelope_only_where_there_is_one(tmp_path):
    pytest.importorskip("matplotlib")
    import dataclasses

    from offboard.identify import plot_identification
    from rrlqr.identify import identify

    result = identify([read_csv_log(_delayed_log(tmp_path / "late.csv", 2, seconds=20.0))], dt=DT,
                      axes=["vd"], max_delay_steps=3)
    legends = plot_identification(result, tmp_path / "with.png")
    assert legends["vd"][0] == "polytope envelope" and len(legends["vd"]) == 4
    point = np.vstack([result.polytope.nominal] * 2)  # every vertex the nominal: no envelope
    flat = dataclasses.replace(result, polytope=dataclasses.replace(result.polytope, vertices=point))
    legends = plot_identification(flat, tmp_path / "without.png")
    assert legends["vd"] == ["setpoint", "measured", "simulated (nominal)"]
    assert (tmp_path / "with.png").stat().st_size > 0 and (tmp_path / "without.png").stat().st_size > 0


def test_a_log_without_airborne_data_is_refused(capsys, tmp_path):
    log = tmp_path / "ground.csv"
    from offboard import LOG_COLUMNS

    log.write_text(",".join(LOG_COLUMNS) + "\n")
    code, _, err = _run(capsys, ["identify", str(log)])
    assert code == 2 and "no airborne data" in err


def _excite(capsys, model, alpha, log, *extra):
    code, out, err = _run(capsys, ["excite", "--fast", "--model", str(model), "--alpha", alpha, "--duration",
                                   "6", "--log", str(log), "--quiet", "--json", *extra])
    assert code == 0, err
    assert json.loads(out)["completed"]


def test_mock_with_a_known_polytope_is_identified(capsys, tmp_path):
    truth = _truth_file(tmp_path / "truth.json")
    logs = []
    for i in range(4):
        alpha = ",".join("1" if j == i else "0" for j in range(4))
        logs.append(tmp_path / f"vertex{i}.csv")
        extra = ["--tlog", str(tmp_path / "vertex0.tlog")] if i == 0 else []
        _excite(capsys, tmp_path / "truth.json", f"fixed:{alpha}", logs[-1], *extra)
    model = tmp_path / "identified.json"
    # the structure is known here (order and delay selection: tests/rrlqr/test_identify.py)
    code, out, err = _run(capsys, ["identify", *map(str, logs), "--max-order", "1", "--max-delay", "0",
                                   "--format", "json", "--output", str(model)])
    assert code == 0, err
    axes = json.loads(out)["identification"]["axes"]
    report = [""]
    for c, name in enumerate(("vn", "ve", "vd", "yaw_rate")):
        r = axes[name]
        g, tc = r["nominal"]["gain"], r["nominal"]["time_constant_s"]
        glo, ghi = r["range"]["gain"]
        tlo, thi = r["range"]["time_constant_s"]
        true_t = (TAU_S[c] * TAU_MULT[0], TAU_S[c] * TAU_MULT[1])
        report.append(f"{name}: order {r['order']} delay {r['delay_steps']}; gain {g:.4f} "
                      f"(true {truth['gain'][c]:.4f}) [{glo:.4f}, {ghi:.4f}] "
                      f"(true [{GAINS[0]}, {GAINS[1]}]); "
                      f"tau {tc:.4f} s (true {truth['tau'][c]:.4f}) [{tlo:.4f}, {thi:.4f}] "
                      f"(true [{true_t[0]:.4f}, {true_t[1]:.4f}])")
        assert g == pytest.approx(truth["gain"][c], rel=0.05)
        assert tc == pytest.approx(truth["tau"][c], rel=0.05)
        assert glo == pytest.approx(GAINS[0], rel=0.10) and ghi == pytest.approx(GAINS[1], rel=0.10)
        assert tlo == pytest.approx(true_t[0], rel=0.10) and thi == pytest.approx(true_t[1], rel=0.10)
    # the tlog of the first flight tells the same story as its CSV log (vertex 0: tau * 0.8, gain 0.85)
    tl, cs = read_tlog(tmp_path / "vertex0.tlog"), read_csv_log(logs[0])
    assert tl.airborne.sum() > 0.9 * cs.airborne.sum()
    code, out, err = _run(capsys, ["identify", str(tmp_path / "vertex0.tlog"), "--max-order", "1",
                                   "--max-delay", "0", "--format", "json"])
    assert code == 0, err
    vn = json.loads(out)["identification"]["axes"]["vn"]["nominal"]
    print("\n".join(report))
    assert vn["gain"] == pytest.approx(GAINS[0], rel=0.02)
    assert vn["time_constant_s"] == pytest.approx(TAU_S[0] * TAU_MULT[0], rel=0.02)


def _layout_file(path: Path, structures, theta_nominal, theta_vertices, name):
    model, layout, w = realize(structures, np.asarray(theta_nominal), np.asarray(theta_vertices), dt=DT,
                               name=name)
    path.write_text(json.dumps({"name": name, "dt": DT, "states": list(layout.states),
                                "inputs": list(layout.inputs), "F0": model.F0.tolist(),
                                "G0": model.G0.tolist(),
                                "F": model.F.tolist(), "G": model.G.tolist(), "Q": w.Q.tolist(),
                                "R": w.R.tolist(), "mu": 1.0}))  # as offboard identify writes it
    return layout


def _first(tau, k):
    a = math.exp(-DT / tau)
    return [a, k * (1 - a)]


@pytest.mark.parametrize("kind", ["horizontal", "delay"])
def test_other_layouts_fly_the_figure8_from_a_model_file(capsys, tmp_path, kind):
    path = tmp_path / f"{kind}.json"
    if kind == "horizontal":  # 4 states: vn, ve, north, east; down and yaw by position hold
        st = [AxisStructure("vn", 1, 0), AxisStructure("ve", 1, 0)]
        nominal = _first(0.4, 0.9) * 2
        verts = [_first(t, k) * 2 for t in (0.3, 0.5) for k in (0.8, 1.0)]
    else:  # every axis one sample late: 8 states and 4 setpoint history states
        st = [AxisStructure(a, 1, 1) for a in ("vn", "ve", "vd", "yaw_rate")]
        nominal = _first(0.3, 1.0) * 4
        verts = [_first(t, k) * 4 for t in (0.25, 0.35) for k in (0.9, 1.1)]
    layout = _layout_file(path, st, nominal, verts, kind)
    assert layout.n == (4 if kind == "horizontal" else 12)
    code, out, err = _run(capsys, ["fly", "--fast", "--model", str(path), "--quiet", "--json"])
    assert code == 0, err
    s = json.loads(out)
    print(f"\n{kind} model ({layout.n} states): RMS {s['rms_position_error_m']:.4f} m, max "
          f"{s['max_position_error_m']:.4f} m")
    assert s["completed"] and s["rms_position_error_m"] < 0.05


def test_a_state_the_controller_cannot_form_is_one_line_naming_it(capsys, tmp_path):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"states": ["vn", "airspeed"], "inputs": ["sp_vn"], "F0": np.eye(2).tolist(),
                                "G0": [[1.0], [0.0]], "F": [np.zeros((2, 2)).tolist()], "G": [[[0.0], [0.0]]],
                                "Q": np.eye(2).tolist(), "R": [[1.0]], "dt": DT}))
    code, _, err = _run(capsys, ["fly", "--fast", "--model", str(path)])
    assert code == 2 and "'airspeed'" in err and len(err.strip().splitlines()) == 1


def test_excite_refuses_an_amplitude_near_the_limits(capsys):
    code, _, err = _run(capsys, ["excite", "--fast", "--amplitude", "1.5", "--axes", "down"])
    assert code == 2 and "--amplitude" in err


#: What identifying the vehicle must buy over the built-in guess: the RMS of the 8 at most this share of the
#: built-in ``px4`` model's on the same plant.
CHAIN_RATIO = 0.7


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "pid"])
def test_end_to_end_on_the_multirotor_plant(capsys, tmp_path, autopilot):
    """excite -> identify (tuned knobs in the model file) -> fly, on both autopilot styles of the multirotor
    plant (PX4's cascade; a PID with the derivative on the error that kicks on every setpoint step): the
    chain completes with no abort and flies the 8 better than the built-in guess."""
    pytest.importorskip("rotorpy")
    log = tmp_path / "excite.csv"
    plant = ["--plant", "multirotor", "--autopilot", autopilot]
    code, out, err = _run(capsys, ["excite", "--fast", *plant, "--axes", "north,east,down",
                                   "--log", str(log), "--quiet", "--json"])
    assert code == 0, err
    windows3, code3 = "not tried", None
    if autopilot == "px4":
        # three windows of the excitation: each window's confidence region is wide (a few seconds of a
        # nonlinear plant); the gain designed over their union must keep the margins, or the model is refused
        model3 = tmp_path / "multirotor3.json"
        code3, out, err = _run(capsys, ["identify", str(log), "--windows", "3", "--max-delay", "0.05",
                                        "--format", "json", "--output", str(model3)])
        if code3 == 0:
            _design_check(model3)
        else:
            assert code3 == 2 and "model refused, not written" in _refusal_line(err) and not model3.exists()
        windows3 = json.loads(out)["identification"]["polytope"]["covers"]
    # the whole log, one estimate with its confidence region
    model = tmp_path / "multirotor.json"
    code, out, err = _run(capsys, ["identify", str(log), "--max-delay", "0.05", "--format", "json",
                                   "--output", str(model)])
    assert code == 0, err
    _design_check(model)
    payload = json.loads(out)
    section = payload["identification"]
    axes = section["axes"]
    assert section["polytope"]["vertices"] > 1
    assert payload["tuning"]["margins"]["delay_margin_steps"] >= 15  # the tuner's 0.15 s at 100 Hz
    results = {}
    for spec in (str(model), "px4"):
        code, out, err = _run(capsys, ["fly", "--fast", *plant, "--model", spec, "--quiet", "--json"])
        assert code == 0, err
        results[spec] = json.loads(out)
    ident, guess = results[str(model)], results["px4"]
    print(f"\nmultirotor ({autopilot} autopilot), identified: " + "; ".join(
        f"{a} order {r['order']} delay {r['delay_steps']} gain {r['nominal']['gain']:.3f} "
        f"[{r['range']['gain'][0]:.3f}, {r['range']['gain'][1]:.3f}] tau "
        f"{r['nominal']['time_constant_s']:.3f} s [{r['range']['time_constant_s'][0]:.3f}, "
        f"{r['range']['time_constant_s'][1]:.3f}]"
        + (f" damping {r['nominal']['damping']:.3f} wn {r['nominal']['natural_frequency_rad_s']:.3f} rad/s"
           if r["nominal"]["damping"] is not None else "")
        + f" fit {r['fit_percent']:.1f} %" for a, r in axes.items()))
    print(f"polytope: {section['polytope']['covers']}; with 3 windows: {windows3} (exit {code3})")
    print(f"identified model: RMS {ident['rms_position_error_m']:.4f} m, max "
          f"{ident['max_position_error_m']:.4f} m; px4 guess: RMS {guess['rms_position_error_m']:.4f} m, max "
          f"{guess['max_position_error_m']:.4f} m; "
          f"ratio RMS {ident['rms_position_error_m'] / guess['rms_position_error_m']:.2f}, max "
          f"{ident['max_position_error_m'] / guess['max_position_error_m']:.2f}")
    assert ident["completed"] and guess["completed"]
    assert ident["rms_position_error_m"] <= CHAIN_RATIO * guess["rms_position_error_m"]
