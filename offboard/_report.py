"""Reading a flight log back, and its plot: the flown 8 over the reference, and error norms over time."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ._flight import LOG_COLUMNS, LOG_TEXT_COLUMNS

__all__ = ["plot_flight", "read_log"]


def read_log(path: str | Path) -> dict[str, np.ndarray]:
    """Read a flight log CSV (columns :data:`offboard.LOG_COLUMNS`) into arrays by column name."""
    with Path(path).open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows or tuple(rows[0]) != LOG_COLUMNS:
        raise ValueError(f"{path} is not a flight log (unexpected header)")
    cols = list(zip(*rows[1:], strict=True)) if len(rows) > 1 else [()] * len(LOG_COLUMNS)
    out: dict[str, np.ndarray] = {}
    for name, values in zip(LOG_COLUMNS, cols, strict=True):
        if name in LOG_TEXT_COLUMNS:
            out[name] = np.asarray(values, dtype=str)
        else:
            out[name] = np.asarray(values, dtype=float)
    return out


def plot_flight(log_path: str | Path, png_path: str | Path, *, title: str = "") -> None:
    """Draw the flown path over the reference (north-east plane) and the error norms over time.

    Needs the ``plot`` extra (matplotlib); uses the Agg backend.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = read_log(log_path)
    track = d["phase"] == "track"
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 5))
    ax1.plot(d["ref_east_m"][track], d["ref_north_m"][track], "k--", lw=1.2, label="reference")
    ax1.plot(d["meas_east_m"], d["meas_north_m"], color="tab:blue", lw=1.0, alpha=0.8, label="flown")
    ax1.set_xlabel("east (m)")
    ax1.set_ylabel("north (m)")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.legend(loc="best")
    ax1.set_title("trajectory (NED, seen from above)")
    t = d["t_ref_s"][track]
    ep = np.sqrt(sum((d[f"meas_{a}"] - d[f"ref_{a}"]) ** 2 for a in ("north_m", "east_m", "down_m")))[track]
    ev = np.sqrt(sum((d[f"meas_{a}"] - d[f"ref_{a}"]) ** 2 for a in ("vn_m_s", "ve_m_s", "vd_m_s")))[track]
    ax2.plot(t, ep, label="||e_p|| (m)")
    ax2.plot(t, ev, label="||e_v|| (m/s)")
    ax2.set_xlabel("time on the trajectory (s)")
    ax2.set_title("tracking error norms")
    ax2.grid(True, alpha=0.3)
    ax2.legend(loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
