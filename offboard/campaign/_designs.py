"""The gains of a campaign: which controllers it flies, and their gains, designed once before the flights.

The robust regulator's two forms (``rrlqr-closed``, ``rrlqr-block``), the nominal LQR and the extended LMI
are gain controllers, each tuned on the design polytope (:func:`design_gains`); ``px4`` and
``feedforward`` need no gain. ``rrlqr-online`` (:mod:`offboard.flight._online`, inline: a campaign's clock
is simulated) starts from ``rrlqr-closed``'s gain and re-designs with its knobs as it flies; it is not in
the default set (:data:`DEFAULT_CONTROLLERS`): each of its flights does about twenty designs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rrlqr import design, nominal_lqr
from rrlqr.vehicles import VehicleModel

from ._family import Family

__all__ = ["CONTROLLERS", "DEFAULT_CONTROLLERS", "GAIN_CONTROLLERS", "ONLINE", "Gains", "design_gains"]

#: The online regulator: ``rrlqr-closed``'s gain and knobs to start from, re-designed in flight.
ONLINE = "rrlqr-online"
#: Controllers a campaign can fly, in table order.
CONTROLLERS = ("rrlqr-closed", ONLINE, "rrlqr-block", "lqr", "lmi", "px4", "feedforward")
#: Those it flies unless told (``--controllers``).
DEFAULT_CONTROLLERS = tuple(c for c in CONTROLLERS if c != ONLINE)
#: The controllers that fly a gain ``u = u_ff + K x`` (designed by :func:`design_gains`).
GAIN_CONTROLLERS = ("rrlqr-closed", "rrlqr-block", "lqr", "lmi")


@dataclass(frozen=True)
class Gains:
    """The gains of a campaign, designed once on the design polytope: controller name -> (m, n) gain.

    ``detail`` says how each was designed (one line per controller); ``position_gains`` the position
    feedback of each on the north axis (1/s, :func:`rrlqr.position_gains`); ``tuned`` whether the knobs were
    chosen by the tuner; ``left_out`` the controllers whose design failed (name -> why; not in ``K``, and
    not flown); ``online_vehicle`` the design model with ``rrlqr-closed``'s knobs (form, ``mu``, weights)
    that ``rrlqr-online`` re-designs with (``None`` when it is not flown).
    """

    K: dict[str, tuple[tuple[float, ...], ...]]
    detail: dict[str, str]
    position_gains: dict[str, float] = field(default_factory=dict)
    tuned: bool = False
    left_out: dict[str, str] = field(default_factory=dict)
    online_vehicle: VehicleModel | None = None


_TUNED_DESIGN = {"rrlqr-closed": "closed", "rrlqr-block": "block", "lqr": "lqr", "lmi": "lmi"}


def design_gains(family: Family, controllers: Sequence[str], vehicle: VehicleModel | None = None, *,
                 progress: Callable[[str], None] | None = None) -> Gains:
    """Design the gains the controllers need on ``vehicle`` (default ``family.design_model()``).

    With ``family.tune`` (the default) each gain controller gets its own knobs from the tuner
    (:func:`rrlqr.tuning.tune`: the worst RMS of the family's figure-8 over the design polytope, under the
    tuning margins, with the family's setpoint limits), so that the comparison is like for like: the robust
    closed and block forms and the nominal LQR (its criterion on the polytope too: it is flown there). The
    LMI design is not tuned here (one SDP per candidate; ``rrlqr tune --design lmi`` does it) and a design
    whose tuning finds no candidate that meets the margins is flown with its untuned settings; the detail
    line says so. Without
    ``family.tune``: the family's ``mu_closed``, ``mu_block``, ``beta`` and the vehicle's weights.

    A design that fails (the LMI infeasible on the design polytope, ...) leaves its controller out of the
    campaign rather than ending it: ``left_out`` and ``detail`` say why.

    Raises
    ------
    rrlqr.validation.MissingExtraError
        ``lmi`` without the ``lmi`` extra (cvxpy).
    """
    vehicle = family.design_model() if vehicle is None else vehicle
    K: dict[str, tuple[tuple[float, ...], ...]] = {}
    detail: dict[str, str] = {}
    left_out: dict[str, str] = {}
    knobs: dict[str, VehicleModel] = {}
    wanted = list(controllers)
    if ONLINE in wanted and "rrlqr-closed" not in wanted:
        wanted.append("rrlqr-closed")  # the online regulator starts from it
    for name in wanted:
        if name not in GAIN_CONTROLLERS:
            continue
        gain, note = None, ""
        if family.tune and name == "lmi":
            note = ("not tuned: one SDP per candidate is too slow for a campaign (rrlqr tune --design lmi "
                    "tunes it; on the built-in polytope none of its candidates meets the margins)")
        elif family.tune:
            gain, note, knobs[name] = _tuned_gain(family, vehicle, name)
        if gain is None:
            try:
                untuned, plain = _untuned_gain(family, vehicle, name)
            except ValueError as exc:
                left_out[name] = str(exc)
                detail[name] = f"LEFT OUT, not flown: {exc}"
                continue
            gain, note = untuned, (f"{plain}; {note}" if note else plain)
            knobs[name] = dataclasses.replace(vehicle, form="closed", mu=family.mu_closed)
        K[name] = tuple(tuple(float(v) for v in row) for row in np.asarray(gain))
        detail[name] = note
        if progress is not None:
            progress(name)
    online_vehicle = None
    if ONLINE in controllers:
        if "rrlqr-closed" in K:
            K[ONLINE], online_vehicle = K["rrlqr-closed"], knobs["rrlqr-closed"]
            detail[ONLINE] = ("starts from rrlqr-closed's gain, re-designs in flight with its knobs (form "
                              f"closed, mu {online_vehicle.mu:.3g}) on the polytope of its recursive "
                              "estimates")
        else:
            left_out[ONLINE] = "rrlqr-closed, which it starts from, was left out"
            detail[ONLINE] = f"LEFT OUT, not flown: {left_out[ONLINE]}"
    if "rrlqr-closed" not in controllers:  # designed only for the online regulator to start from
        for d in (K, detail, left_out):
            d.pop("rrlqr-closed", None)
    return Gains(K, detail, _north_gains(K, vehicle), tuned=family.tune, left_out=left_out,
                 online_vehicle=online_vehicle)


def _tuned_gain(family: Family, vehicle: VehicleModel,
                name: str) -> tuple[np.ndarray | None, str, VehicleModel]:
    """The tuned gain of one controller, its detail line and the vehicle with the tuned knobs (its form,
    ``mu`` and weights); ``(None, why, vehicle)`` when no candidate may fly."""
    from rrlqr import UnsafeGainError
    from rrlqr.tuning import tune

    try:
        r = tune(vehicle, design=_TUNED_DESIGN[name], trajectory=family.trajectory.build(),
                 limits=family.limits())
    except UnsafeGainError as exc:
        return None, f"UNTUNED: no tuned candidate meets the margins ({str(exc).split(';')[0]})", vehicle
    m = r.margins
    pos_rows = [i for i, p in enumerate(vehicle.layout.parsed) if p.kind == "position"]
    knobbed = vehicle
    if r.knobs.mu is not None:
        knobbed = dataclasses.replace(vehicle, form=_TUNED_DESIGN[name], mu=float(r.knobs.mu),
                                      beta=r.knobs.beta, weights=r.knobs.weights(vehicle.weights, pos_rows))
    return r.K, (f"tuned ({r.evaluated} candidates): {r.knobs.describe()}; worst RMS on the design polytope "
                 f"{r.criterion_m:.4f} m, gain margin {m.gain_margin:.2f}, delay margin "
                 f"{m.delay_margin_steps} period(s)"), knobbed


def _untuned_gain(family: Family, vehicle: VehicleModel, name: str) -> tuple[np.ndarray, str]:
    if name == "rrlqr-closed":
        r = design(vehicle.model, vehicle.weights, form="closed", mu=family.mu_closed, method="doubling")
        return r.K, f"closed form, mu_bar {family.mu_closed:g}, residual {r.residual:.1e}"
    if name == "rrlqr-block":
        r = design(vehicle.model, vehicle.weights, form="block", mu=family.mu_block, beta=family.beta,
                   method="doubling")
        return r.K, f"block form, mu {family.mu_block:g}, beta {family.beta:g}"
    if name == "lqr":
        return nominal_lqr(vehicle.model, vehicle.weights), "nominal model, same Q and R"
    from rrlqr.baselines import extended_lmi

    res = extended_lmi(vehicle.model)
    if res.status != "optimal" or res.K is None:
        raise ValueError(f"the extended LMI design failed on the design polytope: {res.detail}")
    return res.K, f"extended LMI (stabilizing, vertex Lyapunov matrices), {res.detail}"


def _north_gains(K: dict[str, Any], vehicle: VehicleModel) -> dict[str, float]:
    from rrlqr import position_gains

    lay = vehicle.layout
    out = {}
    for name, gain in K.items():
        g = position_gains(np.asarray(gain), lay.states, lay.inputs)
        if "vn" in g:
            out[name] = g["vn"]
    return out
