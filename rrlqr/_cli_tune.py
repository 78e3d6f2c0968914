"""``rrlqr tune MODEL``: choose the design's knobs by tracking on the polytope, under the margins.

``MODEL`` is a built-in vehicle (``px4``, ``quadrotor``: what ``offboard fly --model`` and ``rrlqr design
--example`` accept) or a model file with a vehicle layout (``rrlqr.vehicles.vehicle_from_file``). The
tuner is :func:`rrlqr.tuning.tune`; the command prints the chosen knobs, the criterion, the margins, the
trade-off around the chosen candidate and the candidates evaluated per second, and ``--output`` writes a gain
file (the ``rrlqr design --format json`` keys, plus ``knobs``) that ``offboard fly --gain`` and every
``rrlqr`` loader read. Exit code 3 when no candidate meets the margins, 4 for ``--design lmi`` without
cvxpy.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["gain_payload", "register", "run"]


def register(subparsers: Any) -> None:
    """Add the ``tune`` sub-command to an ``argparse`` sub-parsers object."""
    from ._margins import DEFAULT_REQUIREMENTS
    from ._tune import DESIGNS, SetpointLimits
    from .vehicles import VEHICLES

    d, lim = DEFAULT_REQUIREMENTS, SetpointLimits()
    p = subparsers.add_parser(
        "tune", help="choose mu and the weights: tracking the figure-8 on the polytope, under the margins",
        description="Fly the figure-8 offboard fly flies (nominal feed-forward, u = u_ff + K (x - x_ref), "
                    "setpoints limited) on the linear model at every vertex and --samples seeded simplex "
                    "points, for a grid of knobs (mu relative to Q, position and velocity weight scales) "
                    "refined around the best; keep the candidates whose margins meet the requirements and "
                    "choose the smallest worst RMS position error.")
    p.add_argument("model", metavar="MODEL",
                   help=f"built-in vehicle ({', '.join(VEHICLES)}) or a model file (.json, .toml) with "
                        "states and inputs named as rrlqr.vehicles documents")
    p.add_argument("--design", choices=DESIGNS, default="closed",
                   help="Theorem 1 (closed), Lemma 3 (block, beta searched too), the nominal LQR (lqr), or "
                        "the extended H-infinity LMI design on the LQR cost's channel (lmi: a few "
                        "candidates, needs the 'lmi' extra)")
    p.add_argument("--gain-margin", type=float, default=d.gain_margin, metavar="X",
                   help="smallest symmetric input-gain margin required, factor >= 1")
    p.add_argument("--delay-margin", type=int, default=None, metavar="N",
                   help="smallest delay margin required, control periods (default: 0.15 s in periods, 15 at "
                   "100 Hz; the floor offboard fly requires is 2)")
    p.add_argument("--samples", type=int, default=20, metavar="N",
                   help="seeded random simplex points flown besides the vertices")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the simplex points")
    p.add_argument("--period", type=float, default=12.0, metavar="S", help="figure-8 lap duration, s")
    p.add_argument("--max-speed", type=float, default=lim.horizontal_speed_m_s, metavar="M_S",
                   help="horizontal setpoint limit, m/s")
    p.add_argument("--max-vertical-speed", type=float, default=lim.vertical_speed_m_s, metavar="M_S",
                   help="vertical setpoint limit, m/s")
    p.add_argument("--max-yaw-rate", type=float, default=lim.yaw_rate_rad_s, metavar="RAD_S",
                   help="yaw-rate setpoint limit, rad/s")
    p.add_argument("--refine", type=int, default=None, metavar="N",
                   help="rounds of local refinement around the best candidates (default 3; 0 for lmi)")
    p.add_argument("--tradeoff", type=int, default=6, metavar="N",
                   help="rows of the trade-off table (the chosen candidate and its neighbours)")
    p.add_argument("--output", type=Path, metavar="FILE",
                   help="write the tuned gain file (JSON: K, the margins, the knobs)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the text report")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run)


def _vehicle(name: str) -> Any:
    from . import examples
    from .vehicles import VEHICLES, get_vehicle, vehicle_from_file

    if name in VEHICLES:
        return get_vehicle(name)
    if name in examples.EXAMPLES:
        raise ValueError(f"example {name!r} has no vehicle layout (what its states mean on a vehicle), so "
                         f"there is nothing to fly: tune a built-in vehicle ({', '.join(VEHICLES)}) or a "
                         "model file with states and inputs")
    if not Path(name).suffix:
        get_vehicle(name)  # the unknown-name message, with the closest built-in
    return vehicle_from_file(name)


def gain_payload(result: Any, label: str) -> dict[str, Any]:
    """The gain file of a :class:`rrlqr.tuning.TuneResult`: the ``rrlqr design`` keys plus ``knobs``.

    Parameters
    ----------
    result : TuneResult
    label : str
        The model's name in the file.
    """
    from ._io import model_digest

    v = result.vehicle()
    model = v.model
    form = result.design if result.design in ("closed", "block") else None
    knobs = {**result.knobs.as_dict(), "design": result.design, "criterion_m": result.criterion_m,
             "points": result.points, "Q": np.asarray(result.weights.Q).tolist(),
             "R": np.asarray(result.weights.R).tolist(),
             "requirements": {"gain_margin": result.requirements.gain_margin,
                              "delay_margin_steps": result.requirements.delay_margin_steps}}
    return {"format": "rrlqr-gain", "version": 1, "model": label, "model_sha256": model_digest(model),
            "n": model.n, "m": model.m, "dt": model.dt, "form": form, "mu": result.knobs.mu,
            "beta": result.knobs.beta, "rho": 1.0, "states": list(v.layout.states),
            "inputs": list(v.layout.inputs), "method": f"tune ({result.design})",
            "spectral_radius": result.margins.spectral_radius, "margins": result.margins.as_dict(),
            "knobs": knobs, "K": np.asarray(result.K).tolist()}


def _row(c: Any, mark: str, points: int) -> str:
    """One line of the trade-off: RMS (``+``: vertices only, a lower bound), position gain, margins, knobs."""
    pg = "-" if not np.isfinite(c.position_gain_1_s) else f"{c.position_gain_1_s:.2f}"
    crit = f"{c.criterion_m:.4f}" + ("+" if 0 < c.points_flown < points else " ")
    return (f"{mark} {crit:>10}  {pg:>8}  {c.margins_summary():<58}  {c.knobs.describe()}"
            + ("" if c.feasible else f"  [{c.reason}]"))


def run(args: argparse.Namespace) -> int:
    """Run ``rrlqr tune`` for the parsed ``args``; print the report on stdout; return 0.

    Raises
    ------
    ValueError
        Bad options or model (one line).
    UnsafeGainError
        No candidate meets the margins (exit code 3).
    """
    from trajectories import Figure8

    from ._cli_output import jsonable, progress_bar
    from ._margins import MarginRequirements, position_gains, tuning_requirements
    from ._tune import SetpointLimits, TuneGrid, tune

    vehicle = _vehicle(args.model)
    if args.delay_margin is None:
        req = tuning_requirements(float(vehicle.model.dt), gain_margin=args.gain_margin)
    else:
        req = MarginRequirements(gain_margin=args.gain_margin, delay_margin_steps=args.delay_margin)
    limits = SetpointLimits(args.max_speed, args.max_vertical_speed, args.max_yaw_rate)
    if not args.period > 0:
        raise ValueError(f"--period must be > 0, got {args.period}")
    if args.tradeoff < 1:
        raise ValueError(f"--tradeoff must be >= 1, got {args.tradeoff}")
    traj = Figure8(period_s=args.period, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)
    grid = TuneGrid.for_lmi() if args.design == "lmi" else TuneGrid()
    if args.refine is not None:
        if args.refine < 0:
            raise ValueError(f"--refine must be >= 0, got {args.refine}")
        grid = replace(grid, refine=args.refine)
    bar = progress_bar(0, "tune") if not args.no_progress else None

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.update(done - bar.n)

    try:
        res = tune(vehicle, design=args.design, trajectory=traj, requirements=req, limits=limits,
                   samples=args.samples, seed=args.seed, grid=grid, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    lay = vehicle.layout
    gains = position_gains(res.K, lay.states, lay.inputs)
    chosen = res.candidates[res.chosen]
    if args.output is not None:
        text = json.dumps(jsonable(gain_payload(res, vehicle.name))) + "\n"
        try:
            args.output.write_text(text)
        except OSError as exc:
            raise ValueError(f"cannot write {args.output}: {exc.strerror or exc}") from None
    if args.json:
        out = {"model": vehicle.name, "design": res.design, "knobs": res.knobs.as_dict(),
               "criterion_m": res.criterion_m, "worst_point": chosen.worst_point, "points": res.points,
               "position_gains_1_s": gains, "margins": res.margins.as_dict(),
               "requirements": {"gain_margin": req.gain_margin, "delay_margin_steps": req.delay_margin_steps},
               "evaluated": res.evaluated, "rate_per_s": res.rate_per_s, "elapsed_s": res.elapsed_s,
               "K": np.asarray(res.K).tolist(),
               "tradeoff": [c.as_dict() for c in res.tradeoff(args.tradeoff)],
               "candidates": [c.as_dict() for c in res.candidates],
               "output": None if args.output is None else str(args.output)}
        sys.stdout.write(json.dumps(jsonable(out)) + "\n")
        return 0
    where = ("vertex " + str(chosen.worst_point + 1) if chosen.worst_point < vehicle.model.V
             else f"simplex point {chosen.worst_point + 1}")
    lines = [f"tuned {vehicle.name}, {res.design} design, for the figure-8 ({args.period:g} s lap, "
             f"{traj.duration_s:.0f} s) on {res.points} polytope points (the {vehicle.model.V} vertices and "
             f"{args.samples} seeded simplex points); required: gain margin {req.gain_margin:g}, "
             f"delay margin {req.delay_margin_steps} period(s)",
             f"knobs: {res.knobs.describe()}",
             f"worst RMS position error {res.criterion_m:.4f} m (at {where}); position gain "
             + ", ".join(f"{a} {g:.2f}" for a, g in gains.items()) + " 1/s",
             f"margins: {res.margins.describe()}",
             "trade-off (the chosen one first, then the better-tracking ones and why they may not fly, then "
             "its neighbours; RMS+: vertices only, a lower bound):",
             f"  {'RMS (m)':>10}  {'Kp (1/s)':>8}  {'margins':<58}  knobs"]
    lines += [_row(c, "*" if i == 0 else " ", res.points) for i, c in enumerate(res.tradeoff(args.tradeoff))]
    full = sum(c.margins is not None for c in res.candidates)
    lines.append(f"{res.evaluated} candidates in {res.elapsed_s:.1f} s: {res.rate_per_s:.0f} per second "
                 f"(designs, margin screens and flights; {full} full margin check(s) besides)")
    if args.output is not None:
        lines.append(f"gain file written to {args.output}")
    sys.stdout.write("\n".join(lines) + "\n")
    return 0
