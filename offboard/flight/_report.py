"""Reading a flight log back, and the flight picture drawn from it."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ._flight import ENTRY_RULE, LOG_COLUMNS, LOG_TEXT_COLUMNS, EntrySplit, split_entry

__all__ = ["flight_figure", "log_entry_split", "plot_flight", "read_log"]


def read_log(path: str | Path) -> dict[str, np.ndarray]:
    """Read a flight log CSV into arrays by column name: the columns :data:`offboard.LOG_COLUMNS`, then those
    the controller added (numbers; e.g. the online regulator's, :mod:`offboard.flight._online`)."""
    with Path(path).open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows or tuple(rows[0][:len(LOG_COLUMNS)]) != LOG_COLUMNS:
        raise ValueError(f"{path} is not a flight log (unexpected header)")
    header = tuple(rows[0])
    cols = list(zip(*rows[1:], strict=True)) if len(rows) > 1 else [()] * len(header)
    out: dict[str, np.ndarray] = {}
    for name, values in zip(header, cols, strict=True):
        if name in LOG_TEXT_COLUMNS:
            out[name] = np.asarray(values, dtype=str)
        else:
            out[name] = np.asarray(values, dtype=float)
    return out


def log_entry_split(d: dict[str, np.ndarray]) -> tuple[np.ndarray, EntrySplit]:
    """The tracking rows of a flight log (as :func:`read_log` gives it) split at the end of the entry
    transient, by the rule of the flight's summary (:func:`offboard.flight.split_entry`).

    Returns
    -------
    rows : (k,) int ndarray
        Indices of the log's tracking rows that carry a position error (one per control period).
    split : EntrySplit
        ``split.index`` counts within ``rows``.
    """
    rows = np.flatnonzero((d["phase"] == "track") & np.isfinite(d["position_error_m"])
                          & np.isfinite(d["t_ref_s"]))
    return rows, split_entry(d["t_ref_s"][rows], d["position_error_m"][rows])


#: Colours of the phases shaded in the flight picture (the log's ``phase`` values, :class:`offboard.Phase`).
_PHASE_COLOURS = {"connect": "#eeeeee", "arm": "#dddddd", "takeoff": "#cfe2f3", "offboard": "#fce5cd",
                  "track": "#d9ead3", "hold": "#fff2cc", "land": "#f4cccc", "disarm": "#e6e6e6"}
_AXES = ("north", "east", "down")


def _columns() -> dict[str, tuple[str, ...]]:
    """The log columns the picture uses, looked up in :data:`LOG_COLUMNS` (never typed twice)."""
    ref = tuple(c for c in LOG_COLUMNS if c.startswith("ref_"))
    meas = tuple(c for c in LOG_COLUMNS if c.startswith("meas_"))
    sp = tuple(c for c in LOG_COLUMNS if c.startswith("sp_"))
    # state layout of rrlqr.vehicles.STATE_LABELS: velocities (3), yaw rate, positions (3), yaw
    return {"ref_vel": ref[:3], "meas_vel": meas[:3], "ref_pos": ref[4:7], "meas_pos": meas[4:7],
            "sp_vel": sp[:3], "ref_yaw_rate": ref[3:4], "meas_yaw_rate": meas[3:4], "sp_yaw_rate": sp[3:4]}


def _phase_spans(t: np.ndarray, phase: np.ndarray) -> list[tuple[str, float, float]]:
    """Contiguous runs of one phase as ``(phase, t_start, t_end)``; a run ends where the next begins."""
    spans: list[tuple[str, float, float]] = []
    for k in range(len(t)):
        if spans and spans[-1][0] == phase[k]:
            continue
        if spans:
            spans[-1] = (spans[-1][0], spans[-1][1], float(t[k]))
        spans.append((str(phase[k]), float(t[k]), float(t[k])))
    if spans:
        spans[-1] = (spans[-1][0], spans[-1][1], float(t[-1]))
    return spans


def plot_flight(log_path: str | Path, png_path: str | Path, *, title: str = "") -> None:
    """Write the flight picture of :func:`flight_figure` to ``png_path`` (PNG).

    Raises
    ------
    ModuleNotFoundError
        Without the ``plot`` extra (matplotlib).
    ValueError
        The log has no telemetry to draw.
    OSError
        ``png_path`` cannot be written.
    """
    import matplotlib.pyplot as plt

    fig = flight_figure(log_path, title=title)
    try:
        fig.savefig(png_path, dpi=100, bbox_inches="tight")
    finally:
        plt.close(fig)


def flight_figure(log_path: str | Path, *, title: str = ""):
    """Draw the flight picture from a flight log: what an engineer checks after a flight.

    Left column: the path seen from above (east to the right, north up) over the reference, the height
    above the take-off point, and the position error per axis (measured minus reference) with its 3-D norm,
    the entry transient shaded and the maxima after it and in it in the title (:func:`log_entry_split`, the
    rule of the flight's summary: :data:`offboard.flight.ENTRY_RULE`). Right column: the
    velocity setpoint sent against the measured velocity, per axis (north, east, down) and for the yaw rate.
    Every time plot shades the flight's phases (connect ... disarm) and uses the vehicle's clock, s.

    Parameters
    ----------
    log_path : path
        A flight log written by :class:`offboard.Flight` (columns :data:`offboard.LOG_COLUMNS`).
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (Agg backend); the caller saves and closes it.

    Raises
    ------
    ModuleNotFoundError
        Without the ``plot`` extra (matplotlib).
    ValueError
        The log has no telemetry to draw.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    d = read_log(log_path)
    err_rows, entry = log_entry_split(d)
    c = _columns()
    vt = d["vehicle_time_s"]
    have = np.isfinite(vt)
    if not have.any():
        raise ValueError(f"{log_path} holds no telemetry: nothing to draw")
    t = np.where(have, vt - vt[have][0], np.nan)
    keep = have
    t, phase = t[keep], d["phase"][keep]
    col = {name: d[name][keep] for names in c.values() for name in names}
    track = phase == "track"

    fig = plt.figure(figsize=(15, 11))
    grid = fig.add_gridspec(4, 2, height_ratios=(1.6, 1, 1, 1), hspace=0.45, wspace=0.22)
    ax_path = fig.add_subplot(grid[0, 0])
    ax_alt = fig.add_subplot(grid[1, 0])
    ax_err = fig.add_subplot(grid[2, 0], sharex=ax_alt)
    ax_yaw = fig.add_subplot(grid[3, 0], sharex=ax_alt)
    ax_vel = [fig.add_subplot(grid[i, 1], sharex=ax_alt) for i in range(3)]
    ax_note = fig.add_subplot(grid[3, 1])

    north, east = c["meas_pos"][0], c["meas_pos"][1]
    ax_path.plot(col[c["ref_pos"][1]][track], col[c["ref_pos"][0]][track], "k--", lw=1.2, label="reference")
    ax_path.plot(col[east], col[north], color="tab:blue", lw=1.0, alpha=0.85, label="flown (whole flight)")
    ax_path.set_xlabel("east (m)")
    ax_path.set_ylabel("north (m)")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.set_title("path seen from above (north up, east right)")
    ax_path.legend(loc="best", fontsize=8)
    ax_path.grid(True, alpha=0.3)

    ax_alt.plot(t, -col[c["meas_pos"][2]], color="tab:blue", lw=1.0, label="measured")
    ax_alt.plot(t[track], -col[c["ref_pos"][2]][track], "k--", lw=1.0, label="reference")
    ax_alt.set_ylabel("height above\ntake-off (m)")
    ax_alt.set_title("altitude")

    colours = ("tab:red", "tab:green", "tab:purple")
    for axis, ref, meas, colour in zip(_AXES, c["ref_pos"], c["meas_pos"], colours, strict=True):
        ax_err.plot(t[track], (col[meas] - col[ref])[track], lw=1.0, color=colour, label=axis)
    ax_err.axhline(0.0, color="k", lw=0.6)
    ax_err.set_ylabel("position error (m)")
    err_title = "position error per axis while tracking (measured - reference)"
    if len(err_rows):
        te = np.where(have, vt - vt[have][0], np.nan)[err_rows]  # the rows carry telemetry: finite times
        ax_err.plot(te, d["position_error_m"][err_rows], color="k", lw=0.8, label="|e| (3-D)")
        end = te[entry.index] if entry.index < len(te) else te[-1]
        ax_err.axvspan(te[0], end, color="0.55", alpha=0.35, lw=0, zorder=1, label="entry transient")
        after = (f"max |e| {entry.after_max_m:.4f} m after the entry transient"
                 if np.isfinite(entry.after_max_m) else "tracking ended within the entry transient")
        err_title = (f"position error per axis while tracking (measured - reference): {after}; "
                     f"{entry.entry_max_m:.4f} m in it\n(the first {entry.entry_s:.2f} s, shaded: "
                     f"{ENTRY_RULE})")
        if np.isfinite(entry.after_max_m) and entry.entry_max_m > 2.0 * entry.after_max_m > 0.0:
            # the hand-over would flatten the tracking: scale to what follows it (the title gives the entry)
            ax_err.set_ylim(-1.5 * entry.after_max_m, 1.5 * entry.after_max_m)
            err_title += "; the entry clipped"
    ax_err.set_title(err_title, fontsize=9)

    ax_yaw.plot(t, col[c["sp_yaw_rate"][0]], color="tab:orange", lw=1.0, label="setpoint")
    ax_yaw.plot(t, col[c["meas_yaw_rate"][0]], color="tab:blue", lw=0.9, label="measured")
    ax_yaw.set_ylabel("yaw rate (rad/s)")
    ax_yaw.set_title("yaw rate: setpoint and measured")
    ax_yaw.set_xlabel("vehicle time since the first telemetry (s)")

    for ax, axis, sp, meas, ref in zip(ax_vel, _AXES, c["sp_vel"], c["meas_vel"], c["ref_vel"], strict=True):
        ax.plot(t, col[sp], color="tab:orange", lw=1.0, label="setpoint sent")
        ax.plot(t, col[meas], color="tab:blue", lw=0.9, label="measured")
        ax.plot(t[track], col[ref][track], "k--", lw=0.8, label="reference")
        ax.set_ylabel(f"v {axis} (m/s)")
        ax.set_title(f"velocity {axis}: setpoint and measured")
    ax_vel[-1].set_xlabel("vehicle time since the first telemetry (s)")

    spans = _phase_spans(t, phase)
    for ax in (ax_alt, ax_err, ax_yaw, *ax_vel):
        for name, t0, t1 in spans:
            ax.axvspan(t0, t1, color=_PHASE_COLOURS.get(name, "#ffffff"), alpha=0.6, lw=0, zorder=0)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    seen = list(dict.fromkeys(name for name, _, _ in spans))
    ax_note.axis("off")
    ax_note.legend(handles=[Patch(color=_PHASE_COLOURS.get(n, "#ffffff"), label=n) for n in seen],
                   title="phases (shaded)", loc="center", ncol=4, fontsize=9)
    if title:
        fig.suptitle(title)
    return fig
