"""A campaign's outputs: the text table, one JSON object, a CSV of every flight, and the plots."""

from __future__ import annotations

import csv
import math
import tempfile
from collections.abc import Sequence
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..flight._flight import ENTRY_RULE
from ._flights import METRICS, FlightRecord, run_flight
from ._specs import FlightSpec
from ._statistics import HOPES, CampaignResult, summarize

__all__ = ["plot_campaign", "to_json", "to_text", "worst_flights", "write_csv"]


def to_json(result: CampaignResult) -> dict[str, Any]:
    """The campaign as one JSON-friendly object (settings, gains, summary, every flight)."""
    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return clean({
        "plant": result.plant, "seed": result.seed, "flights": result.flights,
        "design_vehicles": result.n_design,
        "held_out_vehicles": result.flights - result.n_design, "controllers": result.controllers,
        "executor": result.executor, "wall_s": result.wall_s, "family": asdict(result.family),
        "gains": {"K": result.gains.K, "detail": result.gains.detail},
        "design_flights": [{"vehicle": r.index, "outcome": r.outcome, "cause": r.cause, "wall_s": r.wall_s}
                           for r in result.design_flights],
        "identification": result.identification,
        "summary": summarize(result), "records": [asdict(r) for r in result.records]})


#: The text table's columns: (metric, statistics shown, heading).
_TABLE = (("rms_position_m", ("median", "p95", "worst"), "RMS pos (m)"),
          ("max_position_m", ("p95", "worst"), "max pos (m)"),
          ("rms_velocity_m_s", ("worst",), "RMS vel"),
          ("effort_m_s", ("median",), "effort"),
          ("saturated_fraction", ("worst",), "satur."))


_STAT_LABEL = {"median": "med", "p95": "p95", "worst": "worst"}


def _why(result: CampaignResult, c: str, other: str, holds: bool) -> str:
    """Why a ratio check holds or fails, from the gains' position feedback (when both are gains)."""
    pg = result.gains.position_gains
    mine, theirs = pg.get(c), pg.get(other)
    if other == "px4":
        return ("the autopilot's position loop (P gain 1.0 1/s on the linear plant, PX4's MPC_XY_P on the "
                "multirotor) lags the reference in the turns" if holds else
                "the robust gain does not buy enough tracking over the autopilot's own loop here")
    if mine is None or theirs is None:
        return ""
    if holds:
        return (f"position feedback {mine:.2f} 1/s against {theirs:.2f} 1/s: each tuned for the worst case "
                "of the design polytope" if result.gains.tuned else
                f"position feedback {mine:.2f} 1/s against {theirs:.2f} 1/s")
    return (f"position feedback {mine:.2f} 1/s against {theirs:.2f} 1/s: the robust design gives up feedback "
            "for a polytope the nominal gain tolerates anyway" + ("" if result.gains.tuned else
                                                                  " (knobs not tuned: --no-tune)"))


def to_text(result: CampaignResult) -> str:
    """The table: one row per controller, the main statistics of each metric, outcomes; the best controller
    per metric; then the checks, each with what it tests and why it holds or fails."""
    s = summarize(result)
    held = result.flights - result.n_design
    lines = [f"campaign: {result.plant} plant, {held} held-out vehicles x {len(result.controllers)} "
             f"controllers = {len(result.records)} flights (seed {result.seed}, {result.executor}, "
             f"{result.wall_s:.1f} s)"]
    if result.design_flights:
        ok = sum(r.outcome == "completed" for r in result.design_flights)
        lines.append(f"design share: {len(result.design_flights)} excitation flights ({ok} completed), "
                     "identified:")
    if result.identification is not None:
        for axis, a in result.identification["axes"].items():
            g, tc = a["range"]["gain"], a["range"]["time_constant_s"]
            lines.append(f"  {axis:<9} order {a['order']}, delay {a['delay_steps']} steps, gain "
                         f"{a['nominal']['gain']:.3f} [{g[0]:.3f}, {g[1]:.3f}], time constant "
                         f"{a['nominal']['time_constant_s']:.3f} s [{tc[0]:.3f}, {tc[1]:.3f}], fit "
                         f"{a['fit_percent']:.1f} %")
        poly = result.identification["polytope"]
        covers = poly.get("covers")
        lines.append(f"  polytope: {poly['kind']}, V = {poly['vertices']}, coverage {poly['coverage']}"
                     + (f"; {covers}" if covers else ""))
    for c, note in result.gains.detail.items():
        pg = result.gains.position_gains.get(c)
        lines.append(f"gain {c}: {note}" + (f"; position feedback {pg:.2f} 1/s" if pg is not None else ""))
    groups = [(head, stats) for _, stats, head in _TABLE]
    head = f"{'controller':<13} {'ok':>4} {'abrt':>4} {'crash':>5} " + " ".join(
        f"{h:^{7 * len(st) + len(st) - 1}}" for h, st in groups)
    sub = " " * 29 + " ".join(" ".join(f"{_STAT_LABEL[k]:>7}" for k in st) for _, st in groups)
    lines += [head, sub]

    def f(v: float | None) -> str:
        return f"{v:7.4f}" if v is not None else f"{'-':>7}"

    for c, e in s["controllers"].items():
        o = e["outcomes"]
        cells = " ".join(" ".join(f(e["metrics"][m][k]) for k in st) for m, st, _ in _TABLE)
        lines.append(f"{c:<13} {o['completed']:>4} {o['aborted']:>4} {o['crashed']:>5} {cells}")
    lines.append(f"max pos: after the entry transient ({ENTRY_RULE}); the entry's own maximum is "
                 "entry_position_m in the records and statistics")
    best = s["best"]
    if best:
        parts = [f"{_TABLE_NAMES[m]} {b['controller']} ({b['worst']:.4f}"
                 + (f" {METRICS[m]})" if METRICS[m] != "1" else ")") for m, b in best.items() if m in METRICS]
        if "completed" in best:
            parts.append(f"most completed {best['completed']['controller']} "
                         f"({best['completed']['completed']} of {held})")
        lines.append("best (smallest worst case): " + ", ".join(parts))
    for c, e in s["checks"].items():
        for other, bound, key, what in HOPES:
            r = e[f"ratio_to_{other}"]
            if r is None:
                continue
            verdict = "holds" if e[key] else "FAILS"
            why = _why(result, c, other, bool(e[key]))
            lines.append(f"check {c} vs {other}: worst RMS {e['worst_rms_m']:.4f} m is {r:.3f} x {other}'s "
                         f"{e[f'worst_rms_{other}_m']:.4f} m (hope <= {bound:g}: {what}): {verdict}"
                         + (f"; {why}" if why else ""))
        lines.append(f"check {c} no crash: {e['crashes']} crash(es) in {held} flights: "
                     f"{'holds' if e['no_crash'] else 'FAILS'}")
    causes: dict[str, int] = {}
    for r in result.records:
        if r.outcome != "completed":
            key = f"{r.controller} {r.outcome}: {r.cause}"
            causes[key] = causes.get(key, 0) + 1
    for k, n in sorted(causes.items()):
        lines.append(f"  {n} x {k}")
    return "\n".join(lines) + "\n"


_TABLE_NAMES = {"rms_position_m": "RMS position", "max_position_m": "max position after the entry",
                "entry_position_m": "max position in the entry",
                "rms_velocity_m_s": "RMS velocity", "effort_m_s": "effort", "saturated_fraction": "saturated"}


def write_csv(result: CampaignResult, path: str | Path) -> None:
    """Every flight, one row (the fields of :class:`FlightRecord`).

    Raises
    ------
    ValueError
        The file cannot be written.
    """
    names = [f.name for f in fields(FlightRecord)]
    try:
        with Path(path).open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for r in result.records:
                w.writerow([getattr(r, n) for n in names])
    except OSError as exc:
        raise ValueError(f"cannot write {path}: {exc.strerror or exc}") from None


def worst_flights(result: CampaignResult, specs: Sequence[FlightSpec]) -> dict[str, FlightSpec]:
    """The spec of the flight with the largest RMS position error, per controller (crashes first)."""
    out: dict[str, FlightSpec] = {}
    for c in result.controllers:
        recs = [r for r in result.records if r.controller == c]
        if not recs:
            continue

        def badness(r: FlightRecord) -> tuple[int, float]:
            rms = r.rms_position_m if math.isfinite(r.rms_position_m) else math.inf
            return ({"crashed": 2, "aborted": 1}.get(r.outcome, 0), rms)

        out[c] = specs[max(recs, key=badness).index]
    return out


def plot_campaign(result: CampaignResult, specs: Sequence[FlightSpec], directory: str | Path) -> list[Path]:
    """Two PNGs in ``directory``: the RMS distribution per controller, and the worst flight of each.

    The worst flights are flown again (deterministic: the same flights) with their logs kept. Needs the
    ``plot`` extra (matplotlib).

    Returns
    -------
    list of Path
        The files written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..flight._report import read_log

    out_dir = Path(directory)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create the plot directory {out_dir}: {exc.strerror or exc}") from None
    cs = [c for c in result.controllers if any(r.controller == c for r in result.records)]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.4 * len(cs) + 2), 4.8))
    data = [[r.rms_position_m for r in result.records
             if r.controller == c and math.isfinite(r.rms_position_m)] for c in cs]
    ax.boxplot([d if d else [np.nan] for d in data], whis=(0, 100), widths=0.5)
    ax.set_xticks(range(1, len(cs) + 1), cs)
    rng = np.random.default_rng(0)
    for i, d in enumerate(data, start=1):
        ax.plot(i + rng.uniform(-0.15, 0.15, len(d)), d, ".", alpha=0.45, ms=4)
    ax.set_yscale("log")
    ax.set_ylabel("RMS position error (m)")
    ax.grid(True, which="both", axis="y", alpha=0.3)
    held = result.flights - result.n_design
    ax.set_title(f"{result.plant} plant: {held} held-out vehicles per controller (whiskers: min to worst)")
    fig.tight_layout()
    files = [out_dir / "rms_distribution.png"]
    fig.savefig(files[0], dpi=110)
    plt.close(fig)

    worst = worst_flights(result, specs)
    n = len(worst)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    # per controller two panels: the path from above, and the position error against time (an along-track
    # lag is invisible in the path)
    fig, axes = plt.subplots(2 * rows, cols, figsize=(5.0 * cols, 6.4 * rows), squeeze=False,
                             gridspec_kw={"height_ratios": [2.2, 1.0] * rows})
    with tempfile.TemporaryDirectory(prefix="campaign-worst-") as tmp:
        for k, (c, spec) in enumerate(worst.items()):
            ax = axes[2 * (k // cols)][k % cols]
            ax_e = axes[2 * (k // cols) + 1][k % cols]
            path = Path(tmp) / f"{c}.csv"
            rec = run_flight(spec, log_path=path)
            d = read_log(path)
            track = d["phase"] == "track"
            ax.plot(d["ref_east_m"][track], d["ref_north_m"][track], "k--", lw=1.2, label="reference")
            ax.plot(d["meas_east_m"][track], d["meas_north_m"][track], lw=1.0, label="flown (tracking)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel("east (m)")
            ax.set_ylabel("north (m)")
            ax.set_title(f"{c}: vehicle {rec.vehicle}, {rec.outcome}\nRMS {rec.rms_position_m:.3f} m, "
                         f"max {rec.max_position_m:.3f} m after the entry ({rec.entry_position_m:.3f} m "
                         "in it)", fontsize=9)
            ax.legend(loc="best", fontsize=7)
            t = d["time_s"][track]
            t = t - t[0] if len(t) else t
            ax_e.plot(t, d["position_error_m"][track], lw=1.0)
            ax_e.set_xlabel("time on the trajectory (s)")
            ax_e.set_ylabel("position error (m)")
            ax_e.grid(True, alpha=0.3)
        for k in range(n, rows * cols):
            axes[2 * (k // cols)][k % cols].set_visible(False)
            axes[2 * (k // cols) + 1][k % cols].set_visible(False)
    fig.suptitle(f"{result.plant} plant: the worst flight of each controller (largest RMS)")
    fig.tight_layout()
    files.append(out_dir / "worst_flights.png")
    fig.savefig(files[1], dpi=110)
    plt.close(fig)
    return files
