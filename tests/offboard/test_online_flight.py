"""``offboard fly --online``: whole flights against the embedded mock (lockstep unless said), the online
controller's log, and its refusals."""

import csv
import json

import numpy as np
import pytest

from offboard.cli import main
from offboard.logs import read_csv_log
from rrlqr import design
from rrlqr.identify import static_gain, time_constant_s
from rrlqr.online import OnlineDesigner
from rrlqr.vehicles import px4

_ROOM = ["--stale-after", "1.0"]  # lockstep on a loaded machine: staleness is judged on the local clock too

#: "It must not make a good case worse": the online RMS on a vehicle that does not change, at most this
#: share of the fixed gain's.
CONSTANT_RATIO = 1.10


def _fly(capsys, *argv):
    code = main(["fly", "--fast", "--quiet", "--json", *argv, *_ROOM])
    out = capsys.readouterr()
    assert code == 0, out.err
    return json.loads(out.out)


@pytest.mark.parametrize("seed", [1, 2])
def test_on_a_vehicle_that_does_not_change_online_is_no_worse(capsys, seed):
    """Two flights of each, compared on their mean RMS: a lockstep flight over a real socket is not
    repeatable to the bit (the take-off steps on the wall clock), and one flight's RMS moved by up to 18 %
    between identical runs (0.0076-0.0090 m, seed 2), more than the margin compared here."""
    fixed = [_fly(capsys, "--seed", str(seed)) for _ in range(2)]
    online = [_fly(capsys, "--seed", str(seed), "--online") for _ in range(2)]
    rms_fixed = float(np.mean([f["rms_position_error_m"] for f in fixed]))
    rms_online = float(np.mean([f["rms_position_error_m"] for f in online]))
    print(f"\nlinear plant, seed {seed}: fixed RMS {rms_fixed:.4f} m, online {rms_online:.4f} m (means of 2)")
    for flight in online:
        r = flight["online"]
        assert flight["completed"] and r["executor"] == "inline"
        assert r["accepted"] >= 1 and r["axes"]["vn"]["updates"] > 500
    assert rms_online <= CONSTANT_RATIO * rms_fixed


@pytest.mark.slow
def test_on_the_multirotor_that_does_not_change_online_is_no_worse(capsys):
    pytest.importorskip("rotorpy")
    fixed = _fly(capsys, "--plant", "multirotor")
    online = _fly(capsys, "--plant", "multirotor", "--online")
    print(f"\nmultirotor: fixed RMS {fixed['rms_position_error_m']:.4f} m, online "
          f"{online['rms_position_error_m']:.4f} m; {online['online']}")
    assert online["completed"]
    assert online["rms_position_error_m"] <= CONSTANT_RATIO * fixed["rms_position_error_m"]


#: chi-square 95 % point with 2 degrees of freedom (a first-order axis has two coefficients).
CHI2_95_2 = 5.991


def test_hovering_does_not_move_the_estimates_beyond_their_confidence(capsys):
    """A hover's setpoint carries no information once the entry transient is over: at most the first
    second's correction is learned from, and every estimate ends inside the 95 % region of the prior (the
    model's nominal) and of its own final covariance about the start."""
    s = _fly(capsys, "--online", "--trajectory", "hover", "--period", "8")
    r = s["online"]
    assert s["completed"] and r["proposals"] >= 5
    d = OnlineDesigner(px4())
    for st, th0, C0 in zip(d.structures, d.theta0, d.covariance0, strict=True):
        a = r["axes"][st.axis]
        dev = np.array(a["theta"]) - th0
        prior = float(dev @ np.linalg.solve(C0, dev))
        final = float(dev @ np.linalg.solve(np.array(a["covariance"]), dev))
        print(f"{st.axis}: {a['updates']} updates, gain {a['gain']:.4f} (start {static_gain(th0, 1):.4f}), "
              f"tau {a['time_constant_s']:.4f} s (start {time_constant_s(th0, 1, 0.01):.4f}); Mahalanobis^2 "
              f"prior {prior:.3g}, final {final:.3g}")
        assert a["updates"] <= 100  # about the entry's first second at 100 Hz, nothing after it
        assert prior < CHI2_95_2 and final < CHI2_95_2


def test_the_log_records_the_online_regulation_and_identify_reads_it(capsys, tmp_path):
    log = tmp_path / "online.csv"
    s = _fly(capsys, "--online", "--log", str(log))
    assert s["completed"]
    with log.open(newline="") as f:
        header, *lines = list(csv.reader(f))
    for col in ("online_vn_theta0", "online_vn_theta1", "online_vn_excited", "online_proposals",
                "online_accepted", "online_blend", "online_gain_margin_low", "online_delay_margin_steps",
                "online_radius", "online_K_sp_vn_north"):
        assert col in header
    rows = [dict(zip(header, line, strict=True)) for line in lines]
    assert any(r["event"].startswith("vehicle: ") for r in rows)  # what the vehicle said, as events
    track = [r for r in rows if r["phase"] == "track"]
    accepted = [float(r["online_accepted"]) for r in rows if r["online_accepted"] != "nan"]
    # counted as the flight goes (a row shows the proposals made before it), the last row all of them
    assert accepted == sorted(accepted) and accepted[-1] == s["online"]["accepted"] >= 1
    # the applied gain's position entry moves when a proposal is blended in, and stays finite
    k = np.array([float(r["online_K_sp_vn_north"]) for r in track])
    assert np.all(np.isfinite(k)) and np.ptp(k) > 0
    series = read_csv_log(log)
    assert len(series.time_s) > 1000
    code = main(["identify", str(log), "--axes", "north,east", "--format", "json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert set(json.loads(out.out)["identification"]["axes"]) == {"vn", "ve"}


@pytest.mark.slow
def test_in_real_time_the_design_runs_in_its_own_process(capsys):
    code = main(["fly", "--online", "--quiet", "--json", "--trajectory", "hover", "--period", "4"])
    out = capsys.readouterr()
    assert code == 0, out.err
    s = json.loads(out.out)
    r = s["online"]
    assert s["completed"] and r["executor"] == "process" and r["proposals"] >= 1 and not r["refused"]


def test_a_gain_written_by_rrlqr_design_is_re_designed_online(capsys, tmp_path):
    """The file ``rrlqr design --format json`` writes records its design (form, mu, Q and R): ``--online``
    takes it and re-designs from it."""
    from rrlqr.cli import main as rrlqr_main

    path = tmp_path / "gain.json"
    assert rrlqr_main(["design", "--example", "px4", "--format", "json", "--output", str(path)]) == 0
    capsys.readouterr()
    code = main(["fly", "--fast", "--quiet", "--json", "--online", "--gain", str(path),
                 "--trajectory", "hover", "--period", "4"])
    out = capsys.readouterr()
    assert code == 0, out.err
    s = json.loads(out.out)
    assert s["completed"] and s["online"]["proposals"] >= 1, s["online"]


def test_a_gain_file_that_does_not_say_its_design_is_not_re_designed(capsys, tmp_path):
    """--online re-designs with the knobs of the gain flown: a file without them is refused, before
    anything is flown."""
    veh = px4()
    K = design(veh.model, veh.weights, form=veh.form, mu=veh.mu, method="doubling").K
    path = tmp_path / "gain.json"
    path.write_text(json.dumps({"K": K.tolist(), "dt": 0.01, "model": "px4"}))
    code = main(["fly", "--fast", "--quiet", "--online", "--gain", str(path)])
    err = capsys.readouterr().err
    assert code == 2 and "does not record the design" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(("argv", "words"), [
    (["--online", "--forgetting", "0"], "--forgetting"),
    (["--online", "--min-excitation", "0"], "--min-excitation"),
    (["--online", "--redesign-every", "-1"], "--redesign-every"),
    (["--online", "--model", "quadrotor"], "setpoints in m/s"),
])
def test_bad_online_input_is_one_line_and_exit_2(capsys, argv, words):
    code = main(["fly", "--fast", "--quiet", *argv])
    err = capsys.readouterr().err
    assert code == 2 and words in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.parametrize("change", ["18:mass_scale=0.7", "18:thrust_scale=0.8"])
def test_after_the_vehicle_changed_online_flies_better_than_the_fixed_robust_gain(capsys, change):
    """Mid-flight (two laps of the 8, tracking from about 2.3 s after arming) the multirotor loses 30 % of
    its mass or 20 % of its thrust while its autopilot keeps the nominal hover thrust: the online regulator
    completes and its RMS after the change is below the fixed robust gain's (the same gain it started
    from)."""
    pytest.importorskip("rotorpy")
    argv = ["--plant", "multirotor", "--laps", "2", "--change", change]
    fixed = _fly(capsys, *argv)
    online = _fly(capsys, *argv, "--online")
    a, b = fixed["vehicle change"], online["vehicle change"]
    print(f"\n{change}: fixed robust RMS before {a['rms_before_m']:.4f} m, after {a['rms_after_m']:.4f} m, "
          f"recovery {a['recovery_s']:.2f} s; online before {b['rms_before_m']:.4f} m, after "
          f"{b['rms_after_m']:.4f} m, recovery {b['recovery_s']:.2f} s; {online['online']['accepted']} of "
          f"{online['online']['proposals']} proposals accepted")
    assert fixed["completed"] and online["completed"]
    assert 10.0 < a["t_ref_s"] < 20.0 and b["t_ref_s"] == pytest.approx(a["t_ref_s"], abs=0.5)  # mid-flight
    assert b["rms_after_m"] < a["rms_after_m"]


def test_a_stop_on_the_control_path_kills_the_design_process_without_waiting_and_close_reaps_it():
    """``_stop`` runs inside the 100 Hz loop: it must not join the worker (up to 2 s with no setpoint);
    the process is killed there and reaped by the flight's final ``close``."""
    from offboard.flight._online import OnlineTrackingController
    from trajectories import Figure8

    vehicle = px4()
    K = design(vehicle.model, vehicle.weights, form=vehicle.form, mu=vehicle.mu, method="doubling").K
    traj = Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)
    ctl = OnlineTrackingController(vehicle, K, traj, designer=OnlineDesigner(vehicle), executor="process")
    joined = []
    ctl.start()
    try:
        worker = ctl._worker
        original = worker.join
        worker.join = lambda timeout=None: (joined.append(timeout), original(timeout))[1]
        ctl._stop("test: online regulation stopped")
        assert ctl.stopped and not joined and ctl._dying is worker
    finally:
        ctl.close()
    assert joined and ctl._dying is None and not worker.is_alive()
