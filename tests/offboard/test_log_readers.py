"""The log readers on logs of known content: which samples are airborne data, times, setpoints, units."""

from __future__ import annotations

import bisect
import math
import struct
import time
from pathlib import Path

import numpy as np
import pytest
from synthetic_log import (
    PX4_OFFBOARD_CUSTOM_MODE,
    PX4_POSCTL_CUSTOM_MODE,
    VELOCITY_YAW_RATE_MASK,
    Tlog,
    write_csv_log,
)

from offboard import LOG_COLUMNS
from offboard.logs import TlogWriter, read_csv_log, read_log, read_tlog, read_ulog

ULOG = Path(__file__).resolve().parents[1] / "data" / "sample_px4_events.ulg"
NAN = float("nan")
PERIOD_S = 0.01
BOOT_S = 100.0  # the vehicle's clock at the first row; the local clock starts at 0


# --- our CSV log --------------------------------------------------------------------------------------------
#: The columns our logger leaves NaN as a group on a row without a setpoint (an event row): every ref_*, sp_*.
NO_SETPOINT = {c: NAN for c in LOG_COLUMNS if c.startswith(("ref_", "sp_"))}


def _csv_rows() -> tuple[list[dict], set[int], list[int]]:
    """Rows of a flight at 100 Hz (one per sample ``k``) with the cases the reader must tell apart; the
    samples that are airborne data, and the samples the series keeps (in order)."""
    rows, not_air = [], {0, 5, 7, 9, 11, 14, 17, 21, 22, 23}
    for k in range(24):
        row = {"time_s": 0.5 + PERIOD_S * k, "vehicle_time_s": BOOT_S + PERIOD_S * k,
               "meas_vn_m_s": 0.01 * k, "meas_ve_m_s": -0.02 * k, "meas_vd_m_s": 0.003 * k,
               "meas_yaw_rate_rad_s": 0.3, "meas_north_m": 10.0 + k, "meas_east_m": 20.0 + k,
               "meas_down_m": -1.0 - 0.001 * k, "meas_yaw_rad": 0.2,
               "sp_vn_m_s": 0.1 * k, "sp_ve_m_s": 0.2, "sp_vd_m_s": -0.1, "sp_yaw_rate_rad_s": 0.01 * k,
               "latency_ms": 4.0}
        if k == 0:
            row["phase"] = "offboard"  # OFFBOARD requested, not tracking yet
        elif k == 5:
            row["mode"] = "POSCTL"  # the pilot took over: the autopilot ignores our setpoints
        elif k == 7:
            row["landed_state"] = "ON_GROUND"
        elif k == 9:
            row |= NO_SETPOINT  # as the logger writes a period without one: no reference either
        elif k == 11:
            row["latency_ms"] = 1.5e3 * PERIOD_S  # its setpoint went out one and a half periods late
        elif k == 12:
            row["latency_ms"] = 0.6e3 * PERIOD_S  # late by less than a period: still on time
        elif k >= 21:
            row["phase"] = "hold"
        rows.append(row)
        if k == 14:  # no fresh telemetry in time: the old sample's setpoint re-sent at an estimated time
            rows.append(row | {"vehicle_time_s": BOOT_S + PERIOD_S * (k + 0.5), "latency_ms": NAN,
                               "meas_vn_m_s": 0.01 * k})
        if k == 17:  # an event row at the same vehicle time, with the latest telemetry: the one kept
            rows.append(row | NO_SETPOINT | {"event": "note", "meas_vn_m_s": 5.0})
    return rows, not_air, list(range(24))


def test_csv_log_airborne_data_is_tracking_in_offboard_in_the_air_on_time(tmp_path):
    rows, not_air, kept = _csv_rows()
    s = read_csv_log(write_csv_log(tmp_path / "flight.csv", rows))
    # the vehicle's clock, one row per vehicle time, the re-sent row left out
    np.testing.assert_allclose(s.time_s, [BOOT_S + PERIOD_S * k for k in kept])
    assert [k for k, a in zip(kept, s.airborne, strict=True) if not a] == sorted(not_air)
    k = np.array(kept, dtype=float)
    np.testing.assert_allclose(s.position_ned_m, np.column_stack([10 + k, 20 + k, -1 - 0.001 * k]))
    vn = 0.01 * k
    vn[17] = 5.0  # the last row of that vehicle time
    np.testing.assert_allclose(s.velocity_ned_m_s, np.column_stack([vn, -0.02 * k, 0.003 * k]))
    np.testing.assert_allclose(s.yaw_rate_rad_s, 0.3)
    np.testing.assert_allclose(s.yaw_rad, 0.2)
    air = s.airborne
    np.testing.assert_allclose(s.setpoint[air], np.column_stack([0.1 * k, 0.2 + 0 * k, -0.1 + 0 * k,
                                                                 0.01 * k])[air])
    assert read_log(tmp_path / "flight.csv").time_s.tolist() == s.time_s.tolist()


def test_csv_log_missing_column_is_refused(tmp_path):
    p = tmp_path / "other.csv"
    p.write_text("time_s,vn\n0,1\n")
    with pytest.raises(ValueError, match="not a flight log of ours"):
        read_csv_log(p)


# --- tlog ---------------------------------------------------------------------------------------------------
def _tlog(path: Path) -> tuple[list[int], set[int]]:
    """A 100 Hz tlog with the cases the reader must tell apart; the samples kept, those not airborne."""
    log = Tlog()
    log.heartbeat(0, PX4_OFFBOARD_CUSTOM_MODE)
    log.landed_state(0, 2)  # MAV_LANDED_STATE_IN_AIR
    kept, not_air = [], {20, 25, 31, 32, 33, 37, 38, 39}
    for k in range(40):
        at, boot_ms = 10_000 * k, 5000 + 10 * k
        if k == 21:  # this sample was not logged (its setpoint, late, is logged after sample 20)
            continue
        kept.append(k)
        log.attitude(at + 50, boot_ms, 0.1, 0.05 * k)
        log.position(at + 100, boot_ms, (k, 2.0 * k, -3.0), (0.01 * k, -0.02 * k, 0.003 * k))
        if k == 15:  # the same sample twice
            log.position(at + 150, boot_ms, (k, 2.0 * k, -3.0), (0.01 * k, -0.02 * k, 0.003 * k))
        mask = VELOCITY_YAW_RATE_MASK | (32 if k == 25 else 0)  # sample 25: the vertical speed not set
        late = 12_000 if k == 20 else 2_000  # microseconds after the sample
        log.setpoint(at + 100 + late, boot_ms, (0.1 * k, 0.2, -0.1), 0.01 * k, mask=mask)
        if k == 10:
            log.heartbeat(at + 5000, 0, gcs=True)  # a ground station's heartbeat: no mode of the vehicle
        if k == 30:
            log.heartbeat(at + 5000, PX4_POSCTL_CUSTOM_MODE)
        if k == 33:
            log.heartbeat(at + 5000, PX4_OFFBOARD_CUSTOM_MODE)
        if k == 36:
            log.landed_state(at + 5000, 4)  # MAV_LANDED_STATE_LANDING
    log.write(path)
    return kept, not_air


def test_tlog_airborne_data_is_the_vehicles_offboard_in_the_air_on_time(tmp_path):
    kept, not_air = _tlog(tmp_path / "flight.tlog")
    s = read_tlog(tmp_path / "flight.tlog")
    k = np.array(kept, dtype=float)
    np.testing.assert_allclose(s.time_s, (5000 + 10 * k) / 1e3)  # time_boot_ms, in seconds
    assert [kk for kk, a in zip(kept, s.airborne, strict=True) if not a] == sorted(not_air)
    np.testing.assert_allclose(s.velocity_ned_m_s, np.column_stack([0.01 * k, -0.02 * k, 0.003 * k]),
                               rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(s.position_ned_m, np.column_stack([k, 2 * k, -3 + 0 * k]), rtol=1e-6)
    np.testing.assert_allclose(s.yaw_rate_rad_s, 0.05 * k, rtol=1e-6, atol=1e-7)
    expected = np.column_stack([0.1 * k, 0.2 + 0 * k, -0.1 + 0 * k, 0.01 * k])
    expected[kept.index(25), 2] = np.nan
    np.testing.assert_allclose(s.setpoint, expected, rtol=1e-6, atol=1e-7)
    assert read_log(tmp_path / "flight.tlog").time_s.tolist() == s.time_s.tolist()


def test_tlog_echo_is_in_force_from_its_own_time_on(tmp_path):
    """Without the ground station's setpoints the autopilot's echo is the setpoint, dated by its own clock:
    an echo stamped after a measurement is in force from the next one."""
    log = Tlog()
    log.heartbeat(0, PX4_OFFBOARD_CUSTOM_MODE)
    log.landed_state(0, 2)
    for k in range(10):
        at, boot_ms = 10_000 * k, 5000 + 10 * k
        log.attitude(at + 50, boot_ms, 0.1, 0.0)
        log.position(at + 100, boot_ms, (0.0, 0.0, -3.0), (0.0, 0.0, 0.0))
        log.setpoint(at + 6000, boot_ms + 5, (0.1 * (k + 1), 0.0, 0.0), 0.0, echo=True)
    s = read_tlog(log.write(tmp_path / "echo.tlog"))
    assert "POSITION_TARGET_LOCAL_NED" in s.note
    assert math.isnan(s.setpoint[0, 0]) and not s.airborne[0]
    np.testing.assert_allclose(s.setpoint[1:, 0], 0.1 * np.arange(1, 10), rtol=1e-6)
    assert s.airborne[1:].all()


def test_tlog_writer_stamps_microseconds_since_the_epoch_and_reads_back(tmp_path):
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    w = TlogWriter(tmp_path / "w.tlog")
    before = time.time()
    for k in range(5):
        w(mavlink.MAVLink_local_position_ned_message(1000 + 10 * k, k, 0, -2, 0.5, 0, 0).pack(mav))
    after = time.time()
    w.close()
    assert w.packets == 5
    data = (tmp_path / "w.tlog").read_bytes()
    stamp = struct.unpack(">Q", data[:8])[0]
    assert math.floor(before * 1e6) <= stamp <= math.ceil(after * 1e6)
    s = read_tlog(tmp_path / "w.tlog")
    np.testing.assert_allclose(s.time_s, 1.0 + 0.01 * np.arange(5))
    np.testing.assert_allclose(s.position_ned_m[:, 0], np.arange(5))
    assert not s.airborne.any()  # no heartbeat, no setpoint: nothing is airborne data


# --- ULog ---------------------------------------------------------------------------------------------------
def test_ulog_setpoint_in_force_from_its_stamp_yaw_rate_zero_when_not_set_landed_not_airborne(tmp_path):
    ULog = pytest.importorskip("pyulog").ULog  # the 'logs' extra
    u = ULog(str(ULOG))
    for d in u.data_list:
        if d.name == "vehicle_local_position_setpoint":
            # the first setpoints (those with a velocity, and three more) were not logged
            first = int(np.flatnonzero(np.isfinite(d.data["vx"]))[0]) + 3
            d.data = {key: v[first:] for key, v in d.data.items()}
            d.data["yawspeed"][::3] = np.nan  # yaw position controlled there
            sp_t, sp = d.data["timestamp"], np.column_stack([d.data[c] for c in ("vx", "vy", "vz",
                                                                                 "yawspeed")])
        if d.name == "vehicle_land_detected":
            flying = np.flatnonzero(d.data["landed"] == 0)
            d.data["landed"][flying[len(flying) // 2]:] = 1  # landed half way through the flight
            ld_t, landed = d.data["timestamp"], d.data["landed"]
        if d.name == "vehicle_local_position":
            t_pos = d.data["timestamp"]
    path = tmp_path / "edited.ulg"
    u.write_ulog(str(path))
    s = read_ulog(path)
    assert np.sum(t_pos < sp_t[0]) > 3  # measurements before the first setpoint logged
    t0 = u.start_timestamp
    np.testing.assert_allclose(s.time_s, (t_pos - t0) / 1e6)
    for i, t in enumerate(t_pos):
        j = bisect.bisect_right(list(sp_t), t) - 1  # the latest setpoint stamped at or before t
        if j < 0:
            assert np.isnan(s.setpoint[i, :3]).all() and not s.airborne[i]
            continue
        want = sp[j].astype(float)
        want[3] = want[3] if np.isfinite(want[3]) else 0.0
        np.testing.assert_allclose(s.setpoint[i], want, rtol=1e-6)
        m = bisect.bisect_right(list(ld_t), t) - 1
        assert s.airborne[i] == (m >= 0 and landed[m] == 0 and bool(np.isfinite(want[:3]).all())), i
    assert s.airborne.any() and not s.airborne.all()
