"""Damaged flight logs: NaN rows, infinite values, a file cut mid-row. Dropped and said so, or refused.

The log is written here in the flight log's schema (:data:`offboard.LOG_COLUMNS`) from a known first-order
velocity loop on the north axis, so that what ``offboard identify`` finds can be compared with the truth.
"""

import csv
import json

import numpy as np
import pytest

from offboard import LOG_COLUMNS, LOG_TEXT_COLUMNS
from offboard.cli import main
from offboard.logs import MIN_INTACT_FRACTION, csv_damage, read_csv_log

DT = 0.01
GAIN, TAU_S = 0.9, 0.3  # the north velocity loop the log is made from
EVENT_ROWS = 3  # before telemetry: every measurement NaN, as the logger writes them


def _row(k, phase, event, meas, ref=None, sp=None, error="nan", latency="nan"):
    nan8 = ["nan"] * 8
    vehicle = "nan" if meas is None else f"{10.0 + k * DT:.4f}"
    return {"time_s": f"{k * DT:.6f}", "utc_time_s": f"{1.7e9 + k * DT:.6f}", "vehicle_time_s": vehicle,
            "t_ref_s": "nan" if ref is None else f"{k * DT:.4f}", "phase": phase, "event": event,
            "mode": "OFFBOARD" if phase == "track" else "AUTO.LOITER", "armed": 1, "landed_state": "IN_AIR",
            **dict(zip([c for c in LOG_COLUMNS if c.startswith("ref_")], ref or nan8, strict=True)),
            **dict(zip([c for c in LOG_COLUMNS if c.startswith("meas_")], meas or nan8, strict=True)),
            **dict(zip([c for c in LOG_COLUMNS if c.startswith("sp_")], sp or ["nan"] * 4, strict=True)),
            "saturated": 0, "position_error_m": error, "latency_ms": latency}


def write_log(path, *, seconds=30.0, seed=0):
    """A log of ``seconds`` of tracking: a PRBS-like north setpoint (0.5 m/s, 0.25 s clock) through
    ``v[k+1] = a v[k] + (1 - a) GAIN u[k]``, a small measurement noise; returns the number of rows."""
    rng = np.random.default_rng(seed)
    n = round(seconds / DT)
    u = np.repeat(rng.choice([-0.5, 0.5], size=n // 25 + 1), 25)[:n]
    a = np.exp(-DT / TAU_S)
    v = np.zeros(n)
    for k in range(n - 1):
        v[k + 1] = a * v[k] + (1 - a) * GAIN * u[k]
    north = np.cumsum(v) * DT
    v_meas = v + rng.normal(0.0, 0.003, n)
    rows = [_row(k, "connect", "connecting" if k == 0 else "heartbeat received", None)
            for k in range(EVENT_ROWS)]
    for k in range(n):
        meas = [f"{v_meas[k]:.6g}", "0", "0", "0", f"{north[k]:.6g}", "0", "-2", "0"]
        ref = ["0"] * 4 + ["0", "0", "-2", "0"]
        rows.append(_row(EVENT_ROWS + k, "track", "", meas, ref, [f"{u[k]:g}", "0", "0", "0"],
                         error=f"{abs(north[k]):.6g}", latency="0.5"))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=LOG_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    return len(rows)


def damage(src, dst, share, how, seed=1):
    """Copy the log, damaging ``share`` of its tracking rows: ``"nan"`` every number of the row, ``"inf"`` the
    measured north velocity; returns how many rows were damaged."""
    with open(src, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    rng = np.random.default_rng(seed)
    picked = rng.choice(np.arange(EVENT_ROWS, len(body)), size=round(share * (len(body) - EVENT_ROWS)),
                        replace=False)
    text = set(LOG_TEXT_COLUMNS)
    for i in picked:
        for j, name in enumerate(header):
            if how == "nan" and name not in text:
                body[i][j] = "nan"
            elif how == "inf" and name == "meas_vn_m_s":
                body[i][j] = "inf"
    with open(dst, "w", newline="") as f:
        csv.writer(f).writerows([header, *body])
    return len(picked)


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    path = tmp_path_factory.mktemp("logs") / "clean.csv"
    return path, write_log(path)


def test_rows_our_logger_writes_are_intact_and_broken_patterns_are_named():
    header = list(LOG_COLUMNS)
    event = [_row(0, "connect", "connecting", None)[c] for c in header]
    track = [_row(5, "track", "", ["0.1"] * 8, ["0"] * 8, ["0.2"] * 4, "0.01", "0.5")[c] for c in header]
    resent = [_row(5, "track", "", ["0.1"] * 8, ["0"] * 8, ["0.2"] * 4, "0.01", "nan")[c] for c in header]
    for row in (event, track, resent):
        assert csv_damage(header, [str(v) for v in row]) is None

    def broken(name, value, row=track):
        out = [str(v) for v in row]
        out[header.index(name)] = value
        return csv_damage(header, out)

    assert csv_damage(header, [str(v) for v in track][:-3]) == "cut short"
    assert csv_damage(header, [*map(str, track), "x"]) == "with extra fields"
    assert broken("meas_vn_m_s", "inf") == "with an infinite value"
    assert broken("sp_vn_m_s", "-inf") == "with an infinite value"
    assert broken("meas_vn_m_s", "0.1.2") == "with an unreadable number"
    assert broken("meas_vn_m_s", "nan") == "with NaN where a number belongs"  # a group partly NaN
    assert broken("time_s", "nan") == "with NaN where a number belongs"
    assert broken("vehicle_time_s", "nan") == "with NaN where a number belongs"  # a measurement undated
    assert broken("vehicle_time_s", "10.0", event) == "with NaN where a number belongs"  # a time, no state
    assert broken("position_error_m", "nan") == "with NaN where a number belongs"


def test_a_clean_log_is_read_without_a_word(clean):
    path, rows = clean
    lines = []
    series = read_csv_log(path, report=lines.append)
    assert lines == [] and len(series.time_s) == rows - EVENT_ROWS


@pytest.mark.parametrize(("how", "share", "words"), [("nan", 0.2, "with NaN where a number belongs"),
                                                     ("inf", 0.05, "with an infinite value")])
def test_damaged_rows_are_dropped_and_counted(clean, tmp_path, how, share, words):
    path, rows = clean
    bad = damage(path, tmp_path / "bad.csv", share, how)
    lines = []
    series = read_csv_log(tmp_path / "bad.csv", report=lines.append)
    assert lines == [f"bad.csv: {bad} of {rows} rows dropped ({bad} {words}); {rows - bad} kept"]
    assert len(series.time_s) == rows - EVENT_ROWS - bad and np.all(np.isfinite(series.velocity_ned_m_s))
    assert lines[0] in series.note


def test_a_log_cut_mid_row_loses_that_row_and_says_so(clean, tmp_path):
    path, rows = clean
    text = path.read_text()
    cut = tmp_path / "cut.csv"
    cut.write_text(text[: text.rstrip("\n").rfind("\n") + 40])  # 40 characters into the last row
    lines = []
    series = read_csv_log(cut, report=lines.append)
    assert lines == [f"cut.csv: 1 of {rows} rows dropped (1 cut short); {rows - 1} kept"]
    assert len(series.time_s) == rows - EVENT_ROWS - 1


def test_a_mostly_damaged_log_is_refused(clean, tmp_path):
    path, rows = clean
    share = 1.0 - MIN_INTACT_FRACTION + 0.1
    bad = damage(path, tmp_path / "bad.csv", share, "nan")
    with pytest.raises(ValueError, match=rf"bad.csv: {bad} of {rows} rows damaged \({bad} with NaN where a "
                       rf"number belongs\): too few intact rows remain \({rows - bad}, fewer than 50%\)"):
        read_csv_log(tmp_path / "bad.csv")


def test_identify_drops_damaged_rows_says_so_per_log_and_refuses_a_ruined_log(clean, tmp_path, capsys):
    path, rows = clean
    nan_log, inf_log, ruined = tmp_path / "nan.csv", tmp_path / "inf.csv", tmp_path / "ruined.csv"
    n_nan = damage(path, nan_log, 0.2, "nan")
    n_inf = damage(path, inf_log, 0.05, "inf", seed=2)
    model = tmp_path / "model.json"
    argv = ["identify", "--axes", "north", "--no-tune", "--format", "json"]
    code = main([*argv, str(nan_log), str(inf_log), "--output", str(model)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert err.splitlines() == [
        f"offboard identify: nan.csv: {n_nan} of {rows} rows dropped ({n_nan} with NaN where a number "
        f"belongs); {rows - n_nan} kept",
        f"offboard identify: inf.csv: {n_inf} of {rows} rows dropped ({n_inf} with an infinite value); "
        f"{rows - n_inf} kept"]
    nominal = json.loads(out)["identification"]["axes"]["vn"]["nominal"]
    with capsys.disabled():
        print(f"\nidentified from logs with {n_nan} NaN and {n_inf} inf rows dropped: gain "
              f"{nominal['gain']:.3f} (true {GAIN}), time constant {nominal['time_constant_s']:.3f} s "
              f"(true {TAU_S})")
    assert nominal["gain"] == pytest.approx(GAIN, rel=0.05)
    assert nominal["time_constant_s"] == pytest.approx(TAU_S, rel=0.05)
    assert model.exists()
    # a log damaged beyond half: one line, exit 2, nothing written
    damage(path, ruined, 0.6, "nan")
    model.unlink()
    code = main([*argv, str(ruined), "--output", str(model)])
    _, err = capsys.readouterr()
    assert code == 2 and not model.exists()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("offboard: error: ") and "too few intact rows" in lines[0]
