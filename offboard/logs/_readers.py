"""Flight-log readers (our CSV logs, MAVLink tlogs, PX4 ULog) and the tlog writer: I/O at the vehicle edge.

Every reader returns one record type, :class:`rrlqr.identify.FlightSeries` (time, velocity setpoint per axis,
measured velocity and position, yaw, airborne flag), that :func:`rrlqr.identify.identify` fits.

* CSV (``offboard fly --log``, ``offboard excite --log``): columns by their names in
  :data:`offboard.LOG_COLUMNS`; time is the vehicle's clock; airborne where the flight was tracking (phase
  ``track``), the vehicle in the air and in OFFBOARD (elsewhere the autopilot ignores our setpoints; after
  tracking the hold request may have taken effect before the heartbeat shows it). A row that re-sends the
  setpoint from an old sample (no fresh telemetry in time: its latency is empty) has an estimated time and
  a stale measurement: it is kept out, and the airborne data is split there into separate segments; so is
  a sample whose setpoint went out more than one period after it (the vehicle flew the previous setpoint
  meanwhile). Damaged rows (:func:`csv_damage`: cut short, a number that is infinite or unreadable, or NaN
  where our logger always writes a number) are dropped, and said so (one line per log, how many and why);
  a log of which fewer than half the rows are intact is refused. The gaps they leave are bridged by the
  fit's resampling up to 5 log periods, and longer ones end a segment (:func:`rrlqr.identify.resample`).
* tlog (pymavlink's format: per packet an 8-byte big-endian time in microseconds since the Unix epoch, then
  the MAVLink packet): LOCAL_POSITION_NED is the measurement (its ``time_boot_ms`` the time),
  SET_POSITION_TARGET_LOCAL_NED (what the ground station sent; dated by the latest position received
  before it) or, when there is none, POSITION_TARGET_LOCAL_NED (the autopilot's echo) the setpoint,
  ATTITUDE the yaw and yaw rate, HEARTBEAT and EXTENDED_SYS_STATE the airborne flag (OFFBOARD and in air);
  a sample answered later than one period (by the log's own clock) ends a segment, as in the CSV.
* ULog (PX4's own log, through ``pyulog``, the ``logs`` extra): ``vehicle_local_position`` the measurement,
  ``vehicle_local_position_setpoint`` (the velocity controller's own setpoint; NaN where an axis is not
  velocity controlled) or else ``trajectory_setpoint`` (what offboard writes) the setpoint, held between
  its samples,
  ``vehicle_land_detected.landed`` the airborne flag. PX4 logs these at 5-10 Hz by default: the series keeps
  the log's own times and says so in its ``note``; resampling onto the model grid is the fit's
  (:func:`rrlqr.identify.resample`), which is honest about what a slow log cannot contain.
"""

from __future__ import annotations

import csv
import math
import struct
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from mavwire import IGNORE_VELOCITY, IGNORE_YAW_RATE, mode_from_custom_mode
from rrlqr.identify import FlightSeries
from rrlqr.validation import MissingExtraError
from rrlqr.vehicles import STATE_LABELS

from ..flight._flight import LOG_COLUMNS, LOG_TEXT_COLUMNS, Phase

__all__ = ["MIN_INTACT_FRACTION", "MissingExtraError", "TlogWriter", "csv_damage", "read_csv_log", "read_log",
           "read_tlog", "read_ulog"]

_MEAS = tuple(f"meas_{n}" for n in STATE_LABELS)
_REF = tuple(f"ref_{n}" for n in STATE_LABELS)
_SP = tuple(c for c in LOG_COLUMNS if c.startswith("sp_"))
#: A CSV log of which fewer than this share of the rows is intact is refused: too little of it is left.
MIN_INTACT_FRACTION = 0.5
#: The words of :func:`csv_damage`, in the order a report lists them.
_DAMAGE = ("cut short", "with extra fields", "with an unreadable number", "with an infinite value",
           "with NaN where a number belongs")


def csv_damage(header: Sequence[str], fields: Sequence[str]) -> str | None:
    """What is wrong with one row of a flight log CSV (``None``: intact), in the words of a report.

    Our logger (:data:`offboard.LOG_COLUMNS`) writes ``nan`` only where a value is not known, and then for a
    whole group: no telemetry yet (every ``meas_*`` and ``vehicle_time_s``), no reference and setpoint on an
    event row (every ``ref_*``, every ``sp_*``). So a row is damaged when it has fewer fields than the
    header (``"cut short"``, a file cut mid-row) or more, a number that does not parse or is infinite, or a
    NaN that breaks that pattern: ``time_s`` NaN, a group partly NaN, a measurement without its vehicle time
    (or the reverse), or a reference without its measurement, setpoint and error.

    Parameters
    ----------
    header : sequence of str
        The log's column names.
    fields : sequence of str
        The row's fields, as :mod:`csv` reads them.
    """
    if len(fields) < len(header):
        return "cut short"
    if len(fields) > len(header):
        return "with extra fields"
    values: dict[str, float] = {}
    for name, text in zip(header, fields, strict=True):
        if name not in LOG_COLUMNS or name in LOG_TEXT_COLUMNS:
            continue
        try:
            v = float(text) if text.strip() else math.nan
        except ValueError:
            return "with an unreadable number"
        if math.isinf(v):
            return "with an infinite value"
        values[name] = v

    def known(names: Sequence[str]) -> bool | None:
        """All finite: True; all NaN (or absent): False; a mix: None."""
        got = [math.isfinite(values[n]) for n in names if n in values]
        return True if got and all(got) else False if not any(got) else None

    meas, ref, sp = known(_MEAS), known(_REF), known(_SP)
    vehicle, t, error = (known((c,)) for c in ("vehicle_time_s", "time_s", "position_error_m"))
    if ("time_s" in values and not t) or None in (meas, ref, sp) or ("vehicle_time_s" in values
                                                                       and vehicle != meas):
        return "with NaN where a number belongs"
    if ref and not (meas and sp and (error or "position_error_m" not in values)):
        return "with NaN where a number belongs"
    return None


def _column(name: str) -> str:
    if name not in LOG_COLUMNS:  # pragma: no cover - a schema change must be followed here
        raise RuntimeError(f"the flight log has no column {name!r}")
    return name


def read_csv_log(path: str | Path, *, report: Callable[[str], None] | None = None) -> FlightSeries:
    """Read a flight log written by ``offboard fly --log`` or ``offboard excite --log``.

    Parameters
    ----------
    path : path
    report : callable, optional
        Called with one line when damaged rows (:func:`csv_damage`) were dropped: how many of how many, and
        why (the line is also appended to the series' ``note``).

    Raises
    ------
    ValueError
        Unreadable file, not one of our flight logs (a column is missing), or fewer than
        :data:`MIN_INTACT_FRACTION` of its rows intact (the message says how many are damaged, and why).
    """
    p = Path(path)
    t_col, mode_col, landed_col, lat_col, phase_col = (
        _column(c) for c in ("vehicle_time_s", "mode", "landed_state", "latency_ms", "phase"))
    if len(_SP) != 4:  # pragma: no cover - schema guard
        raise RuntimeError(f"expected 4 setpoint columns in LOG_COLUMNS, found {_SP}")
    try:
        with p.open(newline="") as f:
            reader = csv.reader(f)
            header = next(reader, [])
            missing = [c for c in (t_col, mode_col, landed_col, lat_col, phase_col, *_MEAS, *_SP)
                       if c not in header]
            if missing:
                raise ValueError(f"{p} is not a flight log of ours (no column {missing[0]!r})")
            lines = [fields for fields in reader if fields]
    except OSError as exc:
        raise ValueError(f"cannot read {p}: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"{p} is not a CSV flight log: {exc}") from None
    verdicts = [csv_damage(header, fields) for fields in lines]
    damage = Counter(why for why in verdicts if why is not None)
    dropped, total = sum(damage.values()), len(lines)
    line = None
    if dropped:
        why = ", ".join(f"{damage[w]} {w}" for w in _DAMAGE if damage[w])
        intact = total - dropped
        if intact < MIN_INTACT_FRACTION * total:
            raise ValueError(f"{p}: {dropped} of {total} rows damaged ({why}): too few intact rows remain "
                             f"({intact}, fewer than {MIN_INTACT_FRACTION:.0%}); refused")
        line = f"{p.name}: {dropped} of {total} rows dropped ({why}); {intact} kept"
        if report is not None:
            report(line)
    rows = [dict(zip(header, fields, strict=True)) for fields, why in zip(lines, verdicts, strict=True)
            if why is None]

    def num(row: dict[str, str], key: str) -> float:
        try:
            return float(row[key])
        except (TypeError, ValueError):
            return math.nan

    t = np.array([num(r, t_col) for r in rows])
    meas = np.array([[num(r, c) for c in _MEAS] for r in rows]).reshape(-1, 8)
    sp = np.array([[num(r, c) for c in _SP] for r in rows]).reshape(-1, 4)
    track = Phase.TRACK.value
    air = np.array([r[phase_col] == track and r[mode_col] == "OFFBOARD" and r[landed_col] == "IN_AIR"
                    for r in rows], dtype=bool)
    latency_ms = np.array([num(r, lat_col) for r in rows])
    fresh = np.isfinite(latency_ms)
    keep = np.isfinite(t) & np.all(np.isfinite(meas), axis=1)
    if len(keep) > 1:  # a re-sent row ends the segment before it: the sample before it is not airborne data
        resent = keep & ~fresh & np.all(np.isfinite(sp), axis=1) & air
        keep &= ~resent
        air &= ~np.r_[resent[1:], False]
        # a setpoint sent more than one period after its sample reached the vehicle late (it flew the
        # previous one meanwhile): that sample ends a segment
        tk = t[keep]
        period_ms = 1e3 * float(np.median(np.diff(tk))) if len(tk) > 1 else math.inf
        air &= ~(fresh & (latency_ms > period_ms))
    t, meas, sp, air = t[keep], meas[keep], sp[keep], air[keep]
    # one row per vehicle time (an event row or a re-send may repeat it): keep the last
    if len(t):
        last = np.r_[np.diff(t) > 0, True]
        t, meas, sp, air = t[last], meas[last], sp[last], air[last]
        order = np.argsort(t, kind="stable")
        t, meas, sp, air = t[order], meas[order], sp[order], air[order]
        ok = np.r_[True, np.diff(t) > 0]
        t, meas, sp, air = t[ok], meas[ok], sp[ok], air[ok]
    air &= np.all(np.isfinite(sp), axis=1)
    rate = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else float("nan")
    note = f"{p.name}: flight log CSV, {len(t)} rows at {rate:.3g} Hz" + (f"; {line}" if line else "")
    return FlightSeries(t, sp, meas[:, 0:3], meas[:, 4:7], meas[:, 7], air, meas[:, 3], source=p.name,
                        note=note)


# --- tlog ------------------------------------------------------------------------------------------------
class TlogWriter:
    """Writes a MAVLink telemetry log (pymavlink's ``.tlog`` format) from the packets a transport sees.

    Use as ``transport.packet_sink = writer`` (a callable taking the packet's bytes); :meth:`close` flushes.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._file: BinaryIO | None = self.path.open("wb")
        except OSError as exc:
            raise ValueError(f"cannot write the telemetry log {self.path}: {exc.strerror or exc}") from None
        self.packets = 0

    def __call__(self, packet: bytes) -> None:
        if self._file is not None:
            self._file.write(struct.pack(">Q", int(time.time() * 1e6)) + packet)
            self.packets += 1

    def close(self) -> None:
        """Flush and close the file."""
        if self._file is not None:
            self._file.close()
            self._file = None


def _tlog_messages(data: bytes) -> list[tuple[int, Any]]:
    from pymavlink.dialects.v20 import common as mavlink2

    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    out = []
    i = 0
    while i + 9 < len(data):
        start = i + 8
        stamp = struct.unpack(">Q", data[i:start])[0]
        magic = data[start]
        if magic == 0xFD:
            length = 12 + data[start + 1] + (13 if data[start + 2] & 0x01 else 0)
        elif magic == 0xFE:
            length = 8 + data[start + 1]
        else:  # not at a record boundary: resynchronize on the next magic byte
            i += 1
            continue
        try:
            msgs = mav.parse_buffer(data[start:start + length]) or []
        except Exception:  # a corrupt packet is skipped, as MAVExplorer does
            msgs = []
        out.extend((stamp, m) for m in msgs if m.get_type() != "BAD_DATA")
        i = start + length
    return out


def read_tlog(path: str | Path) -> FlightSeries:
    """Read a MAVLink telemetry log (module documentation for the messages used).

    Raises
    ------
    ValueError
        Unreadable file, or no LOCAL_POSITION_NED with a setpoint in it.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read {p}: {exc.strerror or exc}") from None
    msgs = _tlog_messages(data)
    sent = any(m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" for _, m in msgs)
    boot_ms = np.array([m.time_boot_ms for _, m in msgs if m.get_type() == "LOCAL_POSITION_NED"], dtype=float)
    steps = np.diff(boot_ms)
    period_us = 1e3 * float(np.median(steps[steps > 0])) if np.any(steps > 0) else math.inf
    sp_kind = "SET_POSITION_TARGET_LOCAL_NED" if sent else "POSITION_TARGET_LOCAL_NED"
    rows: list[list[float]] = []
    sp = [math.nan] * 4
    yaw = (math.nan, math.nan)
    offboard, in_air = False, False
    t_pos = math.nan
    stamp_pos = 0
    for stamp, m in msgs:
        kind = m.get_type()
        if kind == "HEARTBEAT" and m.type != 6:  # not a ground station's (MAV_TYPE_GCS)
            mode = mode_from_custom_mode(m.custom_mode)
            offboard = str(mode) == "OFFBOARD"
        elif kind == "EXTENDED_SYS_STATE":
            in_air = m.landed_state == 2  # MAV_LANDED_STATE_IN_AIR
        elif kind == "ATTITUDE":
            yaw = (m.yaw, m.yawspeed)
        elif kind == sp_kind:
            mask = m.type_mask
            vel = [m.vx, m.vy, m.vz]
            sp = [math.nan if mask & bit else float(v) for bit, v in zip(IGNORE_VELOCITY, vel, strict=True)]
            sp.append(math.nan if mask & IGNORE_YAW_RATE else float(m.yaw_rate))
            if rows and (sent or m.time_boot_ms / 1e3 <= t_pos):
                rows[-1][11:15] = sp  # in force from the latest measurement on
                if sent and stamp - stamp_pos > period_us:
                    rows[-1][10] = 1.0  # sent more than a period after its sample: it came late
        elif kind == "LOCAL_POSITION_NED":
            t_pos = m.time_boot_ms / 1e3
            if rows and t_pos <= rows[-1][0]:
                continue
            stamp_pos = stamp
            rows.append([t_pos, m.vx, m.vy, m.vz, m.x, m.y, m.z, yaw[0], yaw[1], float(offboard and in_air),
                         0.0, *sp])
    if len(rows) < 2:
        raise ValueError(f"{p}: no LOCAL_POSITION_NED stream in the telemetry log")
    a = np.array(rows)
    setpoint = a[:, 11:15]
    air = ((a[:, 9] > 0) & (a[:, 10] == 0) & np.all(np.isfinite(setpoint), axis=1)
           & np.all(np.isfinite(a[:, 7:9]), axis=1))
    rate = 1.0 / float(np.median(np.diff(a[:, 0])))
    return FlightSeries(a[:, 0], setpoint, a[:, 1:4], a[:, 4:7], a[:, 7], air, a[:, 8], source=p.name,
                        note=f"{p.name}: tlog, LOCAL_POSITION_NED at {rate:.3g} Hz, setpoint from {sp_kind}")


# --- ULog ------------------------------------------------------------------------------------------------
def _held(t_from: np.ndarray, values: np.ndarray, t_to: np.ndarray) -> np.ndarray:
    """``values`` sampled at ``t_from`` held (zero-order) at times ``t_to``; NaN before the first sample."""
    idx = np.searchsorted(t_from, t_to, side="right") - 1
    out = values[np.clip(idx, 0, len(values) - 1)].astype(float)
    out[idx < 0] = np.nan
    return out


def read_ulog(path: str | Path) -> FlightSeries:
    """Read a PX4 ULog (module documentation for the topics used).

    Raises
    ------
    MissingExtraError
        ``pyulog`` is not installed (the ``logs`` extra).
    ValueError
        Unreadable file, or a topic that is needed is not in the log.
    """
    try:
        from pyulog import ULog
    except ImportError:
        raise MissingExtraError("reading PX4 ULog files needs pyulog: install the 'logs' extra "
                                "(pip install 'rrlqr[logs]')") from None
    p = Path(path)
    topics = ["vehicle_local_position", "trajectory_setpoint", "vehicle_local_position_setpoint",
              "vehicle_land_detected"]
    try:
        ulog = ULog(str(p), topics)
    except OSError as exc:
        raise ValueError(f"cannot read {p}: {exc.strerror or exc}") from None
    except Exception as exc:  # pyulog raises plain exceptions on corrupt files
        raise ValueError(f"{p} is not a ULog file: {exc}") from None
    data = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    if "vehicle_local_position" not in data:
        raise ValueError(f"{p}: no vehicle_local_position in the log")
    lp = data["vehicle_local_position"]
    t0 = ulog.start_timestamp
    t = (lp["timestamp"] - t0) / 1e6
    if "vehicle_local_position_setpoint" in data:
        ts = data["vehicle_local_position_setpoint"]
        sp_name = "vehicle_local_position_setpoint"
        sp_t = (ts["timestamp"] - t0) / 1e6
        sp_vals = np.column_stack([ts["vx"], ts["vy"], ts["vz"], ts["yawspeed"]])
    elif "trajectory_setpoint" in data:
        ts = data["trajectory_setpoint"]
        sp_name = "trajectory_setpoint"
        sp_t = (ts["timestamp"] - t0) / 1e6
        sp_vals = np.column_stack([ts["velocity[0]"], ts["velocity[1]"], ts["velocity[2]"], ts["yawspeed"]])
    else:
        raise ValueError(f"{p}: no trajectory_setpoint or vehicle_local_position_setpoint in the log")
    sp = np.column_stack([_held(sp_t, sp_vals[:, c], t) for c in range(4)])
    # the yaw-rate setpoint is NaN when yaw is position controlled: zero rate is what is flown then
    sp[:, 3] = np.where(np.isfinite(sp[:, 3]), sp[:, 3], 0.0)
    if "vehicle_land_detected" in data:
        ld = data["vehicle_land_detected"]
        landed = _held((ld["timestamp"] - t0) / 1e6, ld["landed"].astype(float), t)
        air = np.isfinite(landed) & (landed == 0)
    else:
        raise ValueError(f"{p}: no vehicle_land_detected in the log (the airborne part is unknown)")
    air &= np.all(np.isfinite(sp[:, :3]), axis=1)
    vel = np.column_stack([lp["vx"], lp["vy"], lp["vz"]]).astype(float)
    pos = np.column_stack([lp["x"], lp["y"], lp["z"]]).astype(float)
    yaw = np.asarray(lp["heading"], dtype=float)
    keep = np.r_[True, np.diff(t) > 0]
    rate = 1.0 / float(np.median(np.diff(t)))
    sp_rate = 1.0 / float(np.median(np.diff(sp_t))) if len(sp_t) > 1 else float("nan")
    note = (f"{p.name}: ULog, vehicle_local_position at {rate:.3g} Hz, {sp_name} at {sp_rate:.3g} Hz held "
            "between samples")
    return FlightSeries(t[keep], sp[keep], vel[keep], pos[keep], yaw[keep], air[keep], None, source=p.name,
                        note=note)


def read_log(path: str | Path, *, report: Callable[[str], None] | None = None) -> FlightSeries:
    """Read a flight log by its suffix: ``.csv`` (ours), ``.tlog`` (MAVLink), ``.ulg`` (PX4 ULog).

    ``report`` as for :func:`read_csv_log` (our CSV logs).
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".csv":
        return read_csv_log(path, report=report)
    if suffix == ".tlog":
        return read_tlog(path)
    if suffix in (".ulg", ".ulog"):
        return read_ulog(path)
    raise ValueError(f"{path}: unknown log type {suffix or '(no suffix)'!r} (expected .csv, .tlog or .ulg)")
