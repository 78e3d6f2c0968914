"""``offboard excite`` and ``offboard identify``: their command lines (the work: :mod:`offboard.identify`).

``offboard excite`` flies :class:`offboard.identify.ExcitationController` through :class:`offboard.Flight`
(the machinery of ``offboard fly``, every safety rule included) and logs at the control rate; ``offboard
identify LOG...`` turns flight logs into a model file. What each does, and says: :mod:`offboard.identify`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mavwire import add_plant_arguments

from .._cli_common import (
    EXIT_CODES,
    FAST_HELP,
    TRANSPORT_HELP,
    URL_HELP,
    add_gain_check_arguments,
    add_supervision_arguments,
)
from ._commands import run_excite, run_identify

__all__ = ["add_subcommands"]


def add_subcommands(sub: Any) -> None:
    """Register ``excite`` and ``identify`` on the ``offboard`` sub-parsers (each sets ``run``)."""
    e = sub.add_parser("excite", help="from a hover, excite the velocity loop axis by axis, land",
                       description="Take off, hover, send per axis velocity setpoints that excite the "
                       "velocity loop (kept in a box around the hover point by a gentle position "
                       "correction), land. Every safety rule of 'offboard fly' applies. Without --url an "
                       "embedded mock vehicle is flown.", epilog=EXIT_CODES)
    e.add_argument("--url", help=URL_HELP)
    e.add_argument("--transport", choices=("pymavlink", "mavsdk"), default="pymavlink", help=TRANSPORT_HELP)
    e.add_argument("--axes", default="north,east,down,yaw", help="axes to excite, in order "
                   "(north,east,down,yaw; default all four)")
    e.add_argument("--signal", choices=("chirp", "prbs", "steps"), default="prbs",
                   help="excitation per axis, of --amplitude: chirp (a logarithmic sine sweep), prbs (a "
                   "pseudo-random binary sequence, seeded by --seed) or steps (+, -, -, +)")
    e.add_argument("--amplitude", type=float, default=0.5, help="signal amplitude, m/s (rad/s on yaw); "
                   "default 0.5")
    e.add_argument("--duration", type=float, default=20.0, help="signal per axis, s (default 20)")
    e.add_argument("--box", type=float, default=2.0, help="half-width of the box around the hover point, m")
    e.add_argument("--altitude", type=float, default=2.0, help="hover height above the take-off point, m")
    e.add_argument("--rate", type=float, default=100.0, help="control and log rate, Hz (default 100)")
    e.add_argument("--model", default="px4", metavar="NAME|FILE",
                   help="vehicle model: the embedded mock flies it, and the excitation's position hold is "
                   "checked on it before arming (default px4)")
    e.add_argument("--fast", action="store_true", help=FAST_HELP)
    e.add_argument("--alpha", default="random", help="embedded mock: random | fixed:a1,...,aV")
    e.add_argument("--seed", type=int, default=0, help="embedded mock's seed, and the PRBS's")
    e.add_argument("--stale-after", type=float, default=0.2, help="telemetry age that stops the flight, s")
    e.add_argument("--connect-timeout", type=float, default=15.0, help="wait for the vehicle, s")
    e.add_argument("--min-altitude", type=float, default=0.5, metavar="M",
                   help="abort below this height above the take-off point, m (default 0.5)")
    e.add_argument("--abort-error", type=float, metavar="M", help="abort when the vehicle is this far from "
                   "the hover point, m (default 1.5 times --box)")
    e.add_argument("--saturation-timeout", type=float, default=1.0, metavar="S",
                   help="abort when setpoints stay saturated this long, s (default 1)")
    e.add_argument("--recovery-timeout", type=float, default=60.0, metavar="S",
                   help="after an abort or an outage, keep trying hold, land, disarm this long, s")
    e.add_argument("--max-speed", type=float, default=5.0, help="horizontal setpoint limit, m/s")
    e.add_argument("--max-vertical-speed", type=float, default=2.0, help="vertical setpoint limit, m/s")
    e.add_argument("--max-yaw-rate", type=float, default=1.5, help="yaw-rate setpoint limit, rad/s")
    add_supervision_arguments(e, divergence_note=", counted only beyond --box")
    add_gain_check_arguments(e)
    e.add_argument("--log", type=Path, metavar="FILE.csv", help="flight log at the control rate")
    e.add_argument("--tlog", type=Path, metavar="FILE.tlog", help="MAVLink telemetry log (pymavlink)")
    e.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    e.add_argument("--quiet", action="store_true", help="no live progress line")
    e.add_argument("--verbose", action="store_true", help="log everything")
    add_plant_arguments(e)  # the embedded mock's plant
    e.set_defaults(run=run_excite)

    i = sub.add_parser("identify", help="identify the velocity loop and its polytope from flight logs",
                       description="Fit setpoint -> velocity per axis (first order with delay, second "
                       "order with real or complex poles; output error, order and delay by held-out "
                       "simulation fit), refuse fits that cannot be a velocity loop, build the uncertainty "
                       "polytope covering the confidence region of every estimate (one per log or window; a "
                       "direction its covariance does not resolve held at the estimate, and said so) "
                       "plus declared variation, check that its gain may fly, and write a model file.")
    i.add_argument("logs", nargs="+", type=Path, metavar="LOG", help="flight logs: .csv (ours), .tlog, .ulg")
    i.add_argument("--axes", help="axes to identify (north,east,down,yaw); default: every excited axis, "
                   "the others refused")
    i.add_argument("--max-order", type=int, choices=(1, 2), default=2,
                   help="highest model order tried per axis: 1 (first order with delay) or 2 (second order, "
                   "real or complex poles)")
    i.add_argument("--max-delay", type=float, default=0.05, metavar="S", help="largest delay tried, s "
                   "(default 0.05)")
    i.add_argument("--vertex-cap", "--vertices", dest="vertices", type=int, default=16, metavar="N",
                   help="cap on the polytope's vertices; more are reduced to an outer approximation "
                   "(default 16)")
    i.add_argument("--polytope", choices=("hull", "box"), default="hull",
                   help="vertices: the convex hull of the regions when it fits the cap, or always the box "
                   "in their principal coordinates (default hull)")
    i.add_argument("--confidence", type=float, default=0.95, metavar="C", help="confidence level of each "
                   "estimate's region the polytope covers, per axis: a fraction or a percentage "
                   "(default 0.95)")
    i.add_argument("--gain-range", metavar="LOW,HIGH", help="declared variation: multipliers of the static "
                   "gain added to the estimates' regions (e.g. 0.8,1.2)")
    i.add_argument("--tau-range", metavar="LOW,HIGH", help="declared variation: multipliers of the time "
                   "constants (e.g. 0.8,1.25)")
    i.add_argument("--min-fit", type=float, default=50.0, metavar="PERCENT", help="refuse an axis whose "
                   "held-out simulation fit is below this (default 50)")
    i.add_argument("--windows", type=int, default=1, help="estimates per log (default 1)")
    i.add_argument("--rate", type=float, default=100.0, help="the model's rate (control rate), Hz")
    i.add_argument("--name", default="identified", help="model name")
    i.add_argument("--format", choices=("json", "text"), default="text",
                   help="text: one line per axis, the polytope and the design check; json: the "
                   "identification, layout, design check and tuning as one object")
    i.add_argument("--output", type=Path, metavar="MODEL.json", help="write the model file")
    i.add_argument("--no-tune", action="store_true", help="write the default design settings (closed form, "
                   "mu 1, the identification's weights) instead of the knobs rrlqr tune chooses for the "
                   "model (default: tuned for the default figure-8, gain margin 2, delay margin 0.15 s)")
    i.add_argument("--plot", type=Path, metavar="FILE.png", help="measured and simulated velocity per axis "
                   "with the polytope's envelope (where it has one)")
    i.add_argument("--verbose", action="store_true", help="log everything")
    i.set_defaults(run=run_identify)
