"""The flight campaign: pure flights, the simulated link against real UDP, executors, the command line."""

from __future__ import annotations

import asyncio
import csv
import dataclasses
import json
import math
import re
import sys

import numpy as np
import pytest

from offboard import PositionTargetNed, PositionTrackingController, ReferenceVelocityController
from offboard.campaign import (
    CONTROLLERS,
    DEFAULT_CONTROLLERS,
    ONLINE,
    Family,
    FlightSpec,
    LinearVehicle,
    TrajectorySpec,
    classify,
    design_gains,
    identify_family,
    load_family,
    make_excite_specs,
    make_specs,
    run_dask,
    run_excite,
    run_flight,
    run_local,
    sample_multirotor,
    sample_vehicle,
)
from offboard.campaign._simnet import SimulatedLoop, SimulationDeadlock, run_simulated
from offboard.cli import main
from rrlqr.vehicles import px4, trajectory_states
from trajectories import Figure8

FAST = ("rrlqr-closed", "rrlqr-block", "lqr", "px4")


#: A short 8 (10 s of tracking, 1 m up) keeps each flight near half a second of computation.
SHORT = TrajectorySpec(period_s=6.0, size_x_m=0.6, size_y_m=0.3, altitude_m=1.0)


@pytest.fixture(scope="module")
def family() -> Family:
    return Family(trajectory=SHORT)


@pytest.fixture(scope="module")
def gains(family):
    return design_gains(family, FAST)


def frozen(index: int = 0) -> LinearVehicle:
    return LinearVehicle(index, "frozen", (0.0,), ((0.0, 1.0, 0.0, 0.0),), 0.0)


# --- the simulated loop ----------------------------------------------------------------------------------
def test_simulated_clock_jumps_and_datagrams_arrive_in_order_after_the_latency():
    got: list[tuple[float, bytes, tuple]] = []

    class Sink(asyncio.DatagramProtocol):
        def datagram_received(self, data, addr):
            got.append((asyncio.get_running_loop().time(), data, addr))

    async def main_():
        loop = asyncio.get_running_loop()
        rx, _ = await loop.create_datagram_endpoint(Sink, local_addr=("127.0.0.1", 0))
        tx, _ = await loop.create_datagram_endpoint(asyncio.DatagramProtocol, local_addr=("127.0.0.1", 0))
        dest = rx.get_extra_info("sockname")
        t0 = loop.time()
        await asyncio.sleep(3600.0)  # an hour of simulated time
        slept = loop.time() - t0
        for k in range(3):
            tx.sendto(bytes([k]), dest)
        tx.sendto(b"lost", ("127.0.0.1", 1))  # nobody bound there: dropped, as UDP would
        await asyncio.sleep(1e-3)
        with pytest.raises(OSError):
            await loop.create_datagram_endpoint(asyncio.DatagramProtocol, local_addr=("10.1.2.3", 0))
        with pytest.raises(OSError):
            await loop.create_datagram_endpoint(asyncio.DatagramProtocol, local_addr=dest)
        return slept, t0, tx.get_extra_info("sockname"), loop.datagrams

    import time
    wall = time.perf_counter()
    slept, t0, src, counts = run_simulated(main_(), latency_s=1e-4)
    assert time.perf_counter() - wall < 5.0
    assert slept == pytest.approx(3600.0)
    assert [d for _, d, _ in got] == [b"\x00", b"\x01", b"\x02"]
    assert all(a == src for _, _, a in got)
    assert all(t == pytest.approx(t0 + 3600.0 + 1e-4) for t, _, _ in got)
    assert counts == {"delivered": 3, "dropped": 1}


def test_simulated_loop_refuses_to_wait_forever():
    async def forever():
        await asyncio.get_running_loop().create_future()

    with pytest.raises(SimulationDeadlock):
        run_simulated(forever())
    loop = SimulatedLoop()
    with pytest.raises(RuntimeError, match="no threads"):
        loop.run_in_executor(None, print)
    loop.close()


# --- the two controllers without a gain --------------------------------------------------------------------
def test_position_and_reference_velocity_controllers():
    v = px4()
    traj = Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0)
    pos = PositionTrackingController(v, traj)
    pos.origin_ned_m = np.array([1.0, -2.0, 0.0])
    s = trajectory_states(traj, 3.0)
    out = pos.update(3.0, s + 0.1)
    t = out.setpoint
    assert isinstance(t, PositionTargetNed) and t.is_finite()
    smp = traj.sample(3.0)
    np.testing.assert_allclose([t.north_m, t.east_m, t.down_m], smp.position_m + pos.origin_ned_m)
    np.testing.assert_allclose([t.north_m_s, t.east_m_s, t.down_m_s], smp.velocity_m_s)
    np.testing.assert_allclose([t.north_m_s2, t.east_m_s2, t.down_m_s2], smp.acceleration_m_s2, atol=1e-12)
    np.testing.assert_allclose(out.error[4:7], 0.1 - pos.origin_ned_m)
    ff = ReferenceVelocityController(v, traj)
    o2 = ff.update(3.0, s + 5.0)  # no feedback: the state does not matter
    np.testing.assert_allclose(o2.setpoint.as_array(), s[:4])
    with pytest.raises(ValueError):
        pos.update(3.0, np.full(8, np.nan))


# --- flights ------------------------------------------------------------------------------------------------
def test_a_flight_is_a_pure_function_of_its_spec_and_udp_gives_the_same_metrics(family, gains):
    for controller in ("rrlqr-closed", "px4"):
        spec = FlightSpec(0, controller, frozen(), 7, family, gains.K.get(controller))
        a, b = run_flight(spec), run_flight(spec)
        assert a.comparable() == b.comparable()
        assert a.outcome == "completed", a.cause
        assert a.tracking_s == pytest.approx(family.trajectory.build().duration_s + 1.0, abs=0.05)
        udp = run_flight(dataclasses.replace(spec, link="udp"))
        assert udp.outcome == "completed", udp.cause
        # over UDP the lockstep vehicle steps on its own when a setpoint is more than a period of wall time
        # late (a busy machine), which the simulated link never does: within 0.5 % on a quiet machine, 8 %
        # seen with a load average of 10 on 2 cores
        for m in ("rms_position_m", "max_position_m", "rms_velocity_m_s", "effort_m_s"):
            assert getattr(udp, m) == pytest.approx(getattr(a, m), rel=0.12), m
    # the position loop lags the 8 by centimetres to decimetres
    assert a.rms_position_m > 0.05


def test_a_lockstep_flight_holds_on_the_vehicle_clock_and_lands_faster_than_real_time(family, gains,
                                                                                       tmp_path):
    """The bring-down of a lockstep flight: Hold lasts hold_before_land_s (1 s) of vehicle time, and the
    vehicle, flying itself, lands many times faster than the loop's clock runs."""
    spec = FlightSpec(0, "rrlqr-closed", frozen(), 7, family, gains.K.get("rrlqr-closed"))
    rec = run_flight(spec, log_path=tmp_path / "flight.csv")
    assert rec.outcome == "completed", rec.cause
    with open(tmp_path / "flight.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["vehicle_time_s"] != "nan"]

    def span(phase: str, mode: str) -> tuple[float, float]:
        got = [r for r in rows if r["phase"] == phase and r["mode"] == mode]
        return (float(got[-1]["vehicle_time_s"]) - float(got[0]["vehicle_time_s"]),
                float(got[-1]["time_s"]) - float(got[0]["time_s"]))

    held_vehicle_s, held_loop_s = span("hold", "AUTO.LOITER")
    assert 0.95 <= held_vehicle_s <= 1.25 and held_loop_s < 0.8, (held_vehicle_s, held_loop_s)
    land_vehicle_s, land_loop_s = span("land", "AUTO.LAND")
    assert land_vehicle_s > 1.0 and land_vehicle_s > 10 * land_loop_s, (land_vehicle_s, land_loop_s)


def test_a_destabilizing_gain_is_stopped_by_the_supervisor(family):
    K = np.zeros((4, 8))
    K[2, 6] = 3.0  # positive feedback on the height error
    spec = FlightSpec(0, "lqr", frozen(), 1, family, tuple(map(tuple, K)))
    rec = run_flight(spec)
    assert rec.outcome == "aborted"
    assert "diverging" in rec.cause and "landed" in rec.cause
    assert rec.tracking_s < 3.0


def test_ground_contact_or_diverged_physics_is_a_crash():
    assert classify("completed", "ok", lowest_down_m=-1.0, diverged=False) == ("completed", "ok")
    assert classify("aborted", "x", lowest_down_m=0.0, diverged=False)[0] == "crashed"
    assert classify("completed", "ok", lowest_down_m=-1.0, diverged=True) == ("crashed", "physics diverged")


def test_vehicles_depend_on_their_index_only(family):
    a = sample_vehicle(family, 5, 3, V=4, horizon_s=40.0)
    b = sample_vehicle(family, 5, 3, V=4, horizon_s=40.0)
    c = sample_vehicle(family, 5, 4, V=4, horizon_s=40.0)
    assert a == b and a != c
    for alpha in a.alphas:
        assert min(alpha) >= 0 and math.isclose(sum(alpha), 1.0)
    assert a.times_s[0] == 0.0 and (a.kind == "frozen" or a.times_s[-1] >= 40.0)


def test_dask_and_the_local_pool_agree_flight_by_flight(family, gains):
    distributed = pytest.importorskip("distributed")
    specs, n_design = make_specs(family, gains, FAST, flights=10, design_fraction=0.5, seed=11)
    assert len(specs) == 20 and n_design == 5
    local = run_local(specs, workers=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        remote = run_dask(specs, address=cluster.scheduler_address)
    assert [r.comparable() for r in local] == [r.comparable() for r in remote]
    assert sum(r.outcome == "completed" for r in local) >= 15
    assert len({r.vehicle for r in local}) == 5


@pytest.mark.slow
def test_multirotor_design_share_is_excited_identified_and_the_rest_flown():
    pytest.importorskip("rotorpy")
    fam = Family(trajectory=SHORT, excite_duration_s=3.0)
    (excite,) = make_excite_specs(fam, flights=2, design_fraction=0.5, seed=3, plant="multirotor")
    assert excite.vehicle == sample_multirotor(fam, 3, 0)
    rec = run_excite(excite)
    assert rec.outcome == "completed", rec.cause
    vehicle, section = identify_family([rec], fam)
    assert set(section["axes"]) == {"vn", "ve", "vd"}
    assert section["sources"] == ["design vehicle 0"]  # its estimates named by the vehicle, not the log file
    for axis in section["axes"].values():  # a velocity loop: gain near 1, time constant of tenths of a second
        assert 0.5 < axis["nominal"]["gain"] < 2.0 and 0.02 < axis["nominal"]["time_constant_s"] < 2.0
        assert axis["fit_percent"] > 50
    gains = design_gains(fam, ["rrlqr-closed"], vehicle)
    (spec,), n_design = make_specs(fam, gains, ["rrlqr-closed"], flights=2, design_fraction=0.5, seed=3,
                                   plant="multirotor", design_vehicle=vehicle)
    assert n_design == 1 and spec.vehicle.index == 1 and spec.design_vehicle is vehicle
    flown = run_flight(spec)
    assert flown.outcome == "completed", flown.cause
    assert "wind" in flown.vehicle_detail and flown.rms_position_m < 0.5


# --- the command line ---------------------------------------------------------------------------------------
def test_campaign_cli_table_json_csv_and_plots(tmp_path, capsys):
    csv_path, plots, fam = tmp_path / "flights.csv", tmp_path / "plots", tmp_path / "family.json"
    fam.write_text(json.dumps({"trajectory": dataclasses.asdict(SHORT)}))
    argv = ["campaign", "--flights", "2", "--design-fraction", "0.5", "--controllers", "rrlqr-closed,px4",
            "--workers", "1",
            "--seed", "2", "--quiet", "--family", str(fam)]
    assert main([*argv, "--csv", str(csv_path), "--plot", str(plots)]) == 0
    text = capsys.readouterr().out
    assert "rrlqr-closed" in text and "check rrlqr-closed" in text
    rows = list(csv.DictReader(csv_path.open()))
    assert [r["controller"] for r in rows] == ["rrlqr-closed", "px4"]
    assert {p.name for p in plots.iterdir()} == {"rms_distribution.png", "worst_flights.png"}
    assert main([*argv, "--format", "json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["held_out_vehicles"] == 1
    assert [r["rms_position_m"] for r in payload["records"]] == [float(r["rms_position_m"]) for r in rows]
    check = payload["summary"]["checks"]["rrlqr-closed"]
    rms = [float(r["rms_position_m"]) for r in rows]
    assert check["ratio_to_px4"] == pytest.approx(rms[0] / rms[1])


@pytest.mark.parametrize("argv, message", [
    (["--flights", "0"], "--flights must be >= 1"),
    (["--controllers", "rrlqr,px4"], "unknown controller 'rrlqr'"),
    (["--design-fraction", "1.5"], "--design-fraction must be in [0, 1)"),
    (["--workers", "0"], "--workers must be >= 1"),
    (["--family", "/nonexistent/family.toml"], "cannot read the family file"),
    (["--plant", "multirotor", "--design-fraction", "0"], "at least one design vehicle"),
    (["--flights", "2", "--design-fraction", "0.9"], "no held-out vehicle"),
])
def test_campaign_cli_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    assert main(["campaign", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_campaign_cli_without_dask_is_exit_4_with_a_hint(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)
    assert main(["campaign", "--dask", "tcp://127.0.0.1:1", "--quiet"]) == 4
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'rrlqr[cluster]'" in err


def test_campaign_cli_with_no_scheduler_at_the_dask_address_is_one_line_and_exit_4(capsys):
    """A closed port: refused at once by the check made before anything is designed or flown."""
    pytest.importorskip("distributed")
    import socket

    with socket.socket() as s:  # a free port, closed again: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["campaign", "--dask", f"tcp://127.0.0.1:{port}", "--quiet"]) == 4
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert captured.out == "" and len(lines) == 1, captured
    assert lines[0].startswith(f"offboard: no link: no Dask scheduler at tcp://127.0.0.1:{port}: ")
    assert main(["campaign", "--dask", "tcp://127.0.0.1:99999", "--quiet"]) == 2
    assert "bad --dask address" in capsys.readouterr().err


def test_campaign_help_says_what_the_exit_codes_mean(capsys):
    from offboard.campaign.cli import EXIT_CODES

    with pytest.raises(SystemExit) as info:
        main(["campaign", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert info.value.code == 0 and " ".join(EXIT_CODES.split()) in out
    for code in ("0 the campaign ran", "2 bad input", "4 a missing optional extra", "no Dask scheduler"):
        assert code in out


def test_family_file(tmp_path):
    p = tmp_path / "family.toml"
    p.write_text('alpha = "frozen"\ndirichlet = 0.2\n[trajectory]\nperiod_s = 15.0\n')
    fam = load_family(p)
    assert fam.alpha == "frozen" and fam.trajectory.period_s == 15.0
    # one rule with the model file's (rrlqr.validation.check_keys): refused, with the key meant
    for text, message in (("mass = 2.0\n", "unknown key 'mass' (did you mean 'mass_scale'?); known keys: "),
                          ("mu_bar = 2.0\n", f"the family file {p} has unknown key 'mu_bar' "
                           "(did you mean 'mu_closed'?)"),
                          ("[trajectory]\nperiod = 15.0\n", "the [trajectory] table of the family file "
                           f"{p} has unknown key 'period' (did you mean 'period_s'?)")):
        p.write_text(text)
        with pytest.raises(ValueError, match=re.escape(message)):
            load_family(p)
    p.write_text('process_noise_m_s = [0.1, 0.0]\n')
    with pytest.raises(ValueError, match="process_noise_m_s"):
        load_family(p)
    assert set(FAST) <= set(CONTROLLERS)


# --- statistics and the text table (known inputs, known statistics) --------------------------------------
def _records(rms_by_controller: dict[str, list[float]], *, crashed: tuple[str, ...] = ()) -> list:
    from offboard.campaign import FlightRecord

    out = []
    for c, values in rms_by_controller.items():
        for v, rms in enumerate(values):
            outcome = "crashed" if c in crashed and v == 0 else "completed"
            out.append(FlightRecord(len(out), v, c, "test", outcome, "x", rms, 2 * rms, 0.1, 0.5, 0.0, 10.0,
                                    1.0))
    return out


def _result(records, controllers, *, tuned=True, pg=None):
    from offboard.campaign import CampaignResult, Gains

    held = max(r.vehicle for r in records) + 1
    return CampaignResult("linear", 0, held, 0, list(controllers), Family(),
                          Gains({}, {}, pg or {}, tuned=tuned), records, 1.0, "test")


def test_summary_statistics_best_controller_and_checks_from_known_flights():
    from offboard.campaign import summarize, to_text

    rms = {"rrlqr-closed": [0.01, 0.02, 0.04, 0.03], "lqr": [0.01, 0.02, 0.04, 0.03],
           "px4": [0.1, 0.2, 0.05, 0.09]}
    res = _result(_records(rms), rms)
    s = summarize(res)
    st = s["controllers"]["px4"]["metrics"]["rms_position_m"]
    assert st["worst"] == 0.2 and st["median"] == pytest.approx(0.095)
    assert st["p95"] == pytest.approx(np.percentile([0.1, 0.2, 0.05, 0.09], 95))
    assert s["best"]["rms_position_m"] == {"controller": "rrlqr-closed", "worst": 0.04}  # tie: table order
    check = s["checks"]["rrlqr-closed"]
    assert check["ratio_to_lqr"] == 1.0 and check["no_worse_than_lqr"]  # equal gains: holds
    assert check["ratio_to_px4"] == pytest.approx(0.2) and check["at_most_half_of_px4"]
    text = to_text(res)
    assert "best (smallest worst case): RMS position rrlqr-closed (0.0400 m)" in text
    assert "check rrlqr-closed vs lqr: worst RMS 0.0400 m is 1.000 x lqr's 0.0400 m" in text
    assert "holds" in text.split("check rrlqr-closed vs lqr")[1].splitlines()[0]
    table = [line for line in text.splitlines() if line.startswith(("controller", "rrlqr", "lqr "))]
    assert max(len(line) for line in table) <= 110


def test_a_ratio_beyond_the_tolerance_fails_and_says_why():
    from offboard.campaign import RATIO_TOLERANCE, summarize, to_text

    worse = 0.04 * (1 + 3 * RATIO_TOLERANCE)
    rms = {"rrlqr-closed": [0.01, worse], "lqr": [0.01, 0.04], "px4": [0.02, 0.05]}
    res = _result(_records(rms, crashed=("px4",)), rms, tuned=False,
                  pg={"rrlqr-closed": 3.3, "lqr": 6.2})
    s = summarize(res)
    assert not s["checks"]["rrlqr-closed"]["no_worse_than_lqr"]
    assert not s["checks"]["rrlqr-closed"]["at_most_half_of_px4"]  # 0.0401 / 0.05 > 0.5
    assert s["controllers"]["px4"]["outcomes"]["crashed"] == 1
    assert s["best"]["completed"]["controller"] == "rrlqr-closed"  # px4 crashed once
    line = next(ln for ln in to_text(res).splitlines() if ln.startswith("check rrlqr-closed vs lqr"))
    assert "FAILS" in line and "position feedback 3.30 1/s against 6.20 1/s" in line


def test_a_design_that_fails_leaves_its_controller_out_not_the_campaign(monkeypatch, capsys):
    """An LMI infeasible on the design polytope: the LMI is not flown, with the reason; the others are."""
    import rrlqr.baselines
    from rrlqr._baselines import BaselineResult

    detail = "CLARABEL: margin t = -1.18e-09 <= eps = 1e-09"
    monkeypatch.setattr(rrlqr.baselines, "extended_lmi",
                        lambda model, **kw: BaselineResult(None, "infeasible", 0.0, detail=detail))
    family = Family(trajectory=SHORT, tune=False)
    gains = design_gains(family, ("rrlqr-closed", "lmi"))
    assert set(gains.K) == {"rrlqr-closed"} and set(gains.left_out) == {"lmi"}
    assert detail in gains.left_out["lmi"] and gains.detail["lmi"].startswith("LEFT OUT")
    specs, _ = make_specs(family, gains, [c for c in ("rrlqr-closed", "lmi") if c not in gains.left_out],
                          flights=4, design_fraction=0.25, seed=0, plant="linear")
    assert {s.controller for s in specs} == {"rrlqr-closed"} and all(s.K is not None for s in specs)
    # the command says so and flies the rest
    code = main(["campaign", "--controllers", "rrlqr-closed,lmi", "--flights", "3", "--design-fraction",
                 "0.34", "--no-tune", "--workers", "1", "--quiet", "--format", "json"])
    out, err = capsys.readouterr()
    assert code == 0 and "lmi left out (not flown): the extended LMI design failed" in err
    assert json.loads(out.strip().splitlines()[-1])["controllers"] == ["rrlqr-closed"]


def test_the_online_regulator_flies_in_a_campaign_from_the_robust_gain_and_its_knobs(family):
    """``rrlqr-online`` is opt-in, starts from ``rrlqr-closed``'s gain with its knobs, and a flight of it is
    as reproducible as any (its designs run inline on the simulated clock)."""
    assert ONLINE not in DEFAULT_CONTROLLERS and ONLINE in CONTROLLERS
    gains = design_gains(family, [ONLINE])
    assert set(gains.K) == {ONLINE} and gains.online_vehicle is not None
    closed = design_gains(family, ["rrlqr-closed"])
    np.testing.assert_array_equal(np.asarray(gains.K[ONLINE]), np.asarray(closed.K["rrlqr-closed"]))
    assert gains.online_vehicle.form == "closed"
    spec = FlightSpec(0, ONLINE, frozen(), 7, family, gains.K[ONLINE], design_vehicle=gains.online_vehicle)
    a, b = run_flight(spec), run_flight(spec)
    assert a.outcome == "completed", a.cause
    assert a.comparable() == b.comparable()
