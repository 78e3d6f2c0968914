"""The campaign's numbers from known inputs: a flight's metrics from a log, outcomes, statistics, outputs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from synthetic_log import write_csv_log

from offboard.campaign import (
    CampaignResult,
    Family,
    FlightRecord,
    Gains,
    classify,
    make_specs,
    split,
    summarize,
    to_json,
    to_text,
    worst_flights,
)
from offboard.campaign._flights import _metrics

NAN = float("nan")


def _record(index: int, vehicle: int, controller: str, rms: float, *, outcome: str = "completed",
            saturated: float = 0.0) -> FlightRecord:
    return FlightRecord(index, vehicle, controller, "test", outcome, "x", rms, 2 * rms, 0.5 * rms, 1.0,
                        saturated, 10.0, 1.0)


def _result(table: dict[str, list[tuple[float, str]]], *, flights: int | None = None,
            n_design: int = 0) -> CampaignResult:
    """A campaign of ``{controller: [(rms, outcome) per held-out vehicle]}``."""
    records = []
    for c, flown in table.items():
        for v, (rms, outcome) in enumerate(flown):
            records.append(_record(len(records), n_design + v, c, rms, outcome=outcome))
    held = max(len(f) for f in table.values())
    return CampaignResult("linear", 0, held + n_design if flights is None else flights, n_design, list(table),
                          Family(), Gains({}, {}), records, 1.0, "test")


def _completed(values: list[float]) -> list[tuple[float, str]]:
    return [(v, "completed") for v in values]


# --- one flight's metrics, from a log with known errors -----------------------------------------------------
def test_flight_metrics_are_rms_max_and_fractions_over_the_tracking_rows_only(tmp_path):
    err_n = [0.3, -0.4, 0.0, 1.2, 0.1]  # north position error per tracking row, m
    err_e = [0.0, 0.3, 0.2, 0.0, -0.1]
    err_d = [0.0, 0.01, 0.02, 0.03, 0.04]  # the vehicle sinks below the reference (down is positive)
    vel = [0.5, -0.1, 0.2, 0.0, 0.9]  # north velocity error, m/s
    sp = [(1.0, 2.0, 0.0), (0.0, 0.0, -1.0), (3.0, 0.0, 0.0), (0.5, 0.5, 0.5), (0.0, 0.0, 0.0)]
    sat = [1, 0, 0, 1, 0]
    rows = [{"phase": "takeoff", "meas_down_m": -0.2, "meas_north_m": 9.0, "saturated": 1}]
    for k in range(5):
        rows.append({"meas_north_m": err_n[k], "meas_east_m": err_e[k], "meas_vn_m_s": vel[k],
                     "sp_vn_m_s": sp[k][0], "sp_ve_m_s": sp[k][1], "sp_vd_m_s": sp[k][2],
                     "saturated": sat[k], "meas_down_m": -1.0 + err_d[k]})
    # an event row inside tracking (no setpoint on it) and a hold far off the reference, lower than tracking
    rows.insert(3, {"event": "note", "sp_vn_m_s": NAN, "meas_north_m": 50.0})
    rows += [{"phase": "hold", "meas_north_m": 7.0, "meas_vn_m_s": 3.0, "sp_vn_m_s": 4.0, "saturated": 1,
              "meas_down_m": -0.6}] * 3
    rows.append({"phase": "land", "meas_down_m": 0.0})
    m = _metrics(write_csv_log(tmp_path / "f.csv", rows))
    n = len(err_n)
    pos = [math.sqrt(a * a + b * b + c * c) for a, b, c in zip(err_n, err_e, err_d, strict=True)]
    assert m["rms_position_m"] == pytest.approx(math.sqrt(sum(p * p for p in pos) / n))
    assert m["max_position_m"] == pytest.approx(max(pos))
    assert m["rms_velocity_m_s"] == pytest.approx(math.sqrt(sum(v * v for v in vel) / n))
    assert m["effort_m_s"] == pytest.approx(math.sqrt(sum(a * a + b * b + c * c for a, b, c in sp) / n))
    assert m["saturated_fraction"] == pytest.approx(sum(sat) / n)
    # the lowest point while tracking or holding (down is positive toward the ground): the hold at 0.6 m
    assert m["lowest_down_m"] == pytest.approx(-0.6)


def test_a_log_without_tracking_has_no_metrics_but_still_its_lowest_point(tmp_path):
    rows = [{"phase": "takeoff"}, {"phase": "hold", "meas_down_m": -0.4}, {"phase": "land"}]
    m = _metrics(write_csv_log(tmp_path / "f.csv", rows))
    assert all(math.isnan(m[k]) for k in m if k != "lowest_down_m")
    assert m["lowest_down_m"] == pytest.approx(-0.4)


# --- outcomes -----------------------------------------------------------------------------------------------
def test_ground_contact_is_a_crash_just_below_the_crash_height_and_not_well_above_it():
    # a centimetre above the take-off point while tracking is ground contact; a metre up is flying
    assert classify("completed", "ok", lowest_down_m=-0.01, diverged=False) == (
        "crashed", "touched the ground while tracking or holding")
    assert classify("aborted", "why", lowest_down_m=0.3, diverged=False)[0] == "crashed"
    assert classify("aborted", "why", lowest_down_m=-1.0, diverged=False) == ("aborted", "why")
    assert classify("aborted", "why", lowest_down_m=-1.0, diverged=True) == ("crashed", "physics diverged")


# --- statistics ---------------------------------------------------------------------------------------------
def test_median_p95_and_worst_of_known_values():
    values = [float(v) for v in (3, 1, 4, 1, 5, 9, 2, 6, 5, 3, 5, 8, 9, 7, 9, 3, 2, 3, 8, 4)]
    res = _result({"lqr": _completed(values)})
    st = summarize(res)["controllers"]["lqr"]["metrics"]["rms_position_m"]
    ordered = sorted(values)
    n = len(ordered)
    rank = 0.95 * (n - 1)  # linear interpolation between the closest ranks
    lo = math.floor(rank)
    p95 = ordered[lo] + (rank - lo) * (ordered[lo + 1] - ordered[lo])
    median = 0.5 * (ordered[n // 2 - 1] + ordered[n // 2])
    assert st == {"median": pytest.approx(median), "p95": pytest.approx(p95), "worst": max(values)}
    assert st["median"] != pytest.approx(sum(values) / n)  # skewed: the median is not the mean


def test_non_finite_values_are_left_out_of_the_statistics():
    res = _result({"lqr": [(0.2, "completed"), (NAN, "aborted"), (0.4, "completed"), (math.inf, "aborted")],
                   "px4": [(NAN, "aborted"), (NAN, "aborted")]})
    s = summarize(res)
    st = s["controllers"]["lqr"]["metrics"]["rms_position_m"]
    assert st["median"] == pytest.approx(0.3) and st["worst"] == pytest.approx(0.4)
    assert s["controllers"]["px4"]["metrics"]["rms_position_m"] == {"median": None, "p95": None,
                                                                    "worst": None}
    assert s["best"]["rms_position_m"]["controller"] == "lqr"
    # and nothing non-finite reaches the JSON (strict JSON has no NaN)
    payload = json.loads(json.dumps(to_json(res), allow_nan=False))
    assert payload["records"][1]["rms_position_m"] is None


def test_outcomes_are_counted_apart_and_the_most_completed_discounts_crashes():
    res = _result({"lqr": [(0.1, "completed"), (0.1, "completed"), (0.1, "crashed"), (0.1, "crashed")],
                   "px4": [(0.1, "completed"), (0.1, "completed"), (0.1, "aborted"), (0.1, "aborted")]})
    s = summarize(res)
    assert s["controllers"]["lqr"]["outcomes"] == {"completed": 2, "aborted": 0, "crashed": 2}
    assert s["controllers"]["px4"]["outcomes"] == {"completed": 2, "aborted": 2, "crashed": 0}
    assert s["best"]["completed"] == {"controller": "px4", "completed": 2}
    # the table's columns: ok, aborted, crashed
    cols = {line.split()[0]: line.split()[1:4] for line in to_text(res).splitlines()
            if line.startswith(("lqr ", "px4 "))}
    assert cols == {"lqr": ["2", "0", "2"], "px4": ["2", "2", "0"]}


def test_best_controller_has_the_smallest_worst_case():
    res = _result({"px4": _completed([0.1, 0.5]), "lqr": _completed([0.3, 0.2]),
                   "rrlqr-closed": _completed([0.4, 0.45])})
    assert summarize(res)["best"]["rms_position_m"] == {"controller": "lqr", "worst": 0.3}


# --- checks -------------------------------------------------------------------------------------------------
def test_checks_hold_within_the_bound_and_fail_beyond_it():
    res = _result({"rrlqr-closed": _completed([0.1, 0.2]), "lqr": _completed([0.1, 0.25]),
                   "px4": _completed([0.3, 0.3])})
    c = summarize(res)["checks"]["rrlqr-closed"]
    assert c["ratio_to_lqr"] == pytest.approx(0.8) and c["no_worse_than_lqr"] is True
    assert c["ratio_to_px4"] == pytest.approx(2 / 3) and c["at_most_half_of_px4"] is False
    lines = [ln for ln in to_text(res).splitlines() if ln.startswith("check rrlqr-closed vs")]
    assert lines[0].startswith("check rrlqr-closed vs px4") and ": FAILS" in lines[0]
    assert lines[1].startswith("check rrlqr-closed vs lqr") and ": holds" in lines[1]


def test_one_crash_fails_the_no_crash_check():
    res = _result({"rrlqr-block": [(0.1, "completed"), (0.1, "crashed"), (0.1, "completed")],
                   "rrlqr-closed": _completed([0.1, 0.1, 0.1])})
    checks = summarize(res)["checks"]
    assert checks["rrlqr-block"]["crashes"] == 1 and checks["rrlqr-block"]["no_crash"] is False
    assert checks["rrlqr-closed"]["no_crash"] is True
    text = to_text(res)
    assert "check rrlqr-block no crash: 1 crash(es) in 3 flights: FAILS" in text
    assert "check rrlqr-closed no crash: 0 crash(es) in 3 flights: holds" in text


def test_a_ratio_to_a_perfect_controller_is_undefined_not_an_error():
    res = _result({"rrlqr-closed": _completed([0.1]), "px4": _completed([0.0])})
    c = summarize(res)["checks"]["rrlqr-closed"]
    assert c["ratio_to_px4"] is None and c["at_most_half_of_px4"] is None
    assert "check rrlqr-closed vs px4" not in to_text(res)


def test_the_text_counts_the_held_out_vehicles_not_the_design_share():
    res = _result({"rrlqr-closed": _completed([0.1, 0.2, 0.3])}, flights=5, n_design=2)
    text = to_text(res)
    assert text.startswith("campaign: linear plant, 3 held-out vehicles x 1 controllers = 3 flights")
    assert "0 crash(es) in 3 flights" in text


# --- the design share and the worst flights -----------------------------------------------------------------
def test_the_design_share_is_the_nearest_whole_number_of_vehicles():
    for flights in range(1, 41):
        for fraction in (0.1, 0.25, 0.27, 0.5, 0.66, 0.9):
            n = split(flights, fraction)
            assert abs(n - fraction * flights) <= 0.5, (flights, fraction, n)
    fam = Family()
    specs, n_design = make_specs(fam, Gains({}, {}), ["px4"], flights=7, design_fraction=0.3, seed=1)
    assert n_design == 2 and [s.vehicle.index for s in specs] == [2, 3, 4, 5, 6]


def test_the_worst_flight_of_a_controller_is_a_crash_before_a_larger_error():
    records = [_record(0, 0, "lqr", 0.5), _record(1, 1, "lqr", 0.1, outcome="crashed"),
               _record(2, 2, "lqr", 0.9, outcome="aborted"), _record(3, 0, "px4", 0.2),
               _record(4, 1, "px4", NAN, outcome="aborted"), _record(5, 2, "px4", 0.3)]
    res = CampaignResult("linear", 0, 3, 0, ["lqr", "px4"], Family(), Gains({}, {}), records)
    specs = [f"spec {i}" for i in range(len(records))]  # stands for the flight specs, in record order
    assert worst_flights(res, specs) == {"lqr": "spec 1", "px4": "spec 4"}  # an abort without metrics: worst


def test_saturated_fraction_statistics_come_from_the_records():
    records = [_record(i, i, "lqr", 0.1, saturated=s) for i, s in enumerate((0.0, 0.25, 0.5))]
    res = CampaignResult("linear", 0, 3, 0, ["lqr"], Family(), Gains({}, {}), records)
    st = summarize(res)["controllers"]["lqr"]["metrics"]["saturated_fraction"]
    assert st["worst"] == 0.5 and st["median"] == 0.25
    assert np.isclose(st["p95"], 0.25 + 0.9 * 0.25)
