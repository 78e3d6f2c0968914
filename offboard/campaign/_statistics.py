"""A campaign's statistics: per controller, the median, 95th percentile and worst case of every metric, the
outcomes, the best controller per metric, and the checks the campaign is meant to answer."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._designs import Gains
from ._family import Family
from ._flights import METRICS, ExciteRecord, FlightRecord

__all__ = ["HOPES", "RATIO_TOLERANCE", "CampaignResult", "summarize"]


@dataclass
class CampaignResult:
    """A campaign's records with its settings and gains (what the outputs are made from)."""

    plant: str
    seed: int
    flights: int
    n_design: int
    controllers: list[str]
    family: Family
    gains: Gains
    records: list[FlightRecord]
    wall_s: float = 0.0
    executor: str = ""
    design_flights: list[ExciteRecord] = field(default_factory=list)
    identification: dict[str, Any] | None = None


def _stats(values: Iterable[float]) -> dict[str, float | None]:
    a = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if a.size == 0:
        return {"median": None, "p95": None, "worst": None}
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "worst": float(a.max())}


#: Relative tolerance of the ratio checks: two gains that coincide fly the same flights, and a ratio of
#: 1.0 (to the digits printed) must not read as "worse".
RATIO_TOLERANCE = 1e-3


#: The campaign's hopes: (other controller, bound on the ratio of worst-case RMS, key, what it tests).
HOPES = (
    ("px4", 0.5, "at_most_half_of_px4",
     "the robust gain tracks at least twice as well as the autopilot's own position loop, worst case"),
    ("lqr", 1.0, "no_worse_than_lqr",
     "robustness costs nothing against the nominal LQR (designed ignoring the uncertainty), worst case"),
)


def summarize(result: CampaignResult) -> dict[str, Any]:
    """Per controller: flights, outcomes, median / p95 / worst of every metric; the best controller per
    metric; and the campaign's checks.

    The checks (the hopes the campaign tests, :data:`HOPES`): the robust regulator's worst-case RMS position
    error at most half that of ``px4``, no worse than ``lqr``'s (ratios within :data:`RATIO_TOLERANCE` of
    the bound hold), and no crash, for each ``rrlqr-*`` flown. A value is ``None`` when a controller it needs
    was not flown. ``best`` names, per metric, the controller with the smallest worst case (ties: the
    smaller median, then table order) and the one with the most completed flights.
    """
    per: dict[str, Any] = {}
    for c in result.controllers:
        recs = [r for r in result.records if r.controller == c]
        outcomes = {k: sum(r.outcome == k for r in recs) for k in ("completed", "aborted", "crashed")}
        per[c] = {"flights": len(recs), "outcomes": outcomes,
                  "metrics": {m: _stats(getattr(r, m) for r in recs) for m in METRICS},
                  "wall_s": _stats(r.wall_s for r in recs)}
    best: dict[str, Any] = {}
    for m in METRICS:
        ranked = [(e["metrics"][m]["worst"], e["metrics"][m]["median"], i, c)
                  for i, (c, e) in enumerate(per.items()) if e["metrics"][m]["worst"] is not None]
        if ranked:
            w, _, _, c = min(ranked)
            best[m] = {"controller": c, "worst": w}
    if per:
        c = max(per, key=lambda k: (per[k]["outcomes"]["completed"] - per[k]["outcomes"]["crashed"],
                                    -list(per).index(k)))
        best["completed"] = {"controller": c, "completed": per[c]["outcomes"]["completed"]}
    checks: dict[str, Any] = {}
    for c in ("rrlqr-closed", "rrlqr-block"):
        if c not in per:
            continue
        worst = per[c]["metrics"]["rms_position_m"]["worst"]
        entry: dict[str, Any] = {"worst_rms_m": worst, "crashes": per[c]["outcomes"]["crashed"],
                                 "no_crash": per[c]["outcomes"]["crashed"] == 0}
        for other, bound, key, _ in HOPES:
            ow = per.get(other, {}).get("metrics", {}).get("rms_position_m", {}).get("worst")
            ratio = None if worst is None or ow in (None, 0.0) else worst / ow
            entry[f"ratio_to_{other}"] = ratio
            entry[f"worst_rms_{other}_m"] = ow
            entry[key] = None if ratio is None else bool(ratio <= bound * (1.0 + RATIO_TOLERANCE))
        checks[c] = entry
    return {"controllers": per, "best": best, "checks": checks}
