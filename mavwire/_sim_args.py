"""The command-line options of a simulated vehicle's plant, for every command that runs a mock vehicle.

``sitl-mock`` and the ground station's commands that embed a mock vehicle (``offboard fly`` and
``offboard excite`` without ``--url``) declare the same options with :func:`add_plant_arguments`. They live
here, with no simulation code, so that a ground station's command line declares them without loading the
mock: flying a real drone imports no module of :mod:`sitl_mock`. What the options mean, and the plants
themselves, are the mock's (:class:`sitl_mock.PlantOptions`, :func:`sitl_mock.plant_options_from_args`).
"""

from __future__ import annotations

import argparse
import re

from rrlqr.validation import unknown_choice

__all__ = ["AIRFRAMES", "AUTOPILOTS", "CHANGE_ANNOUNCEMENT", "CHANGE_KEYS", "PLANTS", "add_plant_arguments",
           "plant_kind"]

#: How the mock vehicle's STATUSTEXT announcing a scheduled change begins (``--change``): the mock writes it
#: and a flight's summary looks for it.
CHANGE_ANNOUNCEMENT = "vehicle change at "

#: The built-in plants: the uncertain model itself, and a rigid-body multirotor (extra ``sim``).
PLANTS = ("linear", "multirotor")
#: Built-in airframes of the multirotor plant (rotorpy's parameter sets).
AIRFRAMES = ("px4-sih", "hummingbird", "crazyflie")
#: Autopilot styles of the multirotor plant.
AUTOPILOTS = ("px4", "pid")
#: The keys of ``--change`` per built-in plant (their meaning and checks: :mod:`sitl_mock._changes`).
CHANGE_KEYS: dict[str, tuple[str, ...]] = {
    "multirotor": ("mass_scale", "thrust_scale", "drag_scale", "motor_tau_scale", "wind"),
    "linear": ("alpha",),
}

_DOTTED = r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*"
_FACTORY = re.compile(rf"^{_DOTTED}:{_DOTTED}$")


def plant_kind(text: str) -> str:
    """``text`` if it names a built-in plant (:data:`PLANTS`) or a factory as ``MODULE:NAME``.

    ``MODULE`` is a dotted module path that Python can import (``package.module``), ``NAME`` the plant
    factory in it (a dotted attribute path: ``make_plant``, ``Plants.make``).

    Raises
    ------
    ValueError
        Anything else, with the closest built-in plant suggested.

    Examples
    --------
    >>> plant_kind("linear"), plant_kind("my_sims.point_mass:factory")
    ('linear', 'my_sims.point_mass:factory')
    """
    if not isinstance(text, str):
        raise ValueError(f"plant must be one of {', '.join(PLANTS)} or MODULE:FACTORY, got {text!r}")
    if text in PLANTS or _FACTORY.match(text):
        return text
    raise unknown_choice("value", text, PLANTS, also="or MODULE:FACTORY, a plant of your own")


def _plant_argument(text: str) -> str:
    try:
        return plant_kind(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_plant_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the plant options to a command line, in a group of their own.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        Gets ``--plant``, ``--airframe``, ``--mass-scale``, ``--drag-scale``, ``--motor-tau-scale``,
        ``--thrust-scale``, ``--wind``, ``--autopilot`` and ``--change`` (repeatable, a list of
        ``T:KEY=VALUE[,KEY=VALUE...]`` specs or None, checked by :class:`sitl_mock.PlantOptions`); read them
        back with :func:`sitl_mock.plant_options_from_args`. A misspelt ``--plant`` gets the closest
        built-in plant suggested; a :class:`rrlqr.cli.OneLineParser` does the same for ``--autopilot``, and
        :func:`sitl_mock.PlantOptions` for ``--airframe``.
    """
    g = parser.add_argument_group("plant (what the mock vehicle flies)")
    g.add_argument("--plant", type=_plant_argument, default="linear",
                   metavar="linear|multirotor|MODULE:FACTORY",
                   help="linear: the uncertain model itself (default); multirotor: a rigid-body quadrotor "
                        "behind a PX4-style controller (extra 'sim'); MODULE:FACTORY: a plant of your own, "
                        "made by FACTORY of the importable MODULE (the sitl_mock.Plant protocol)")
    g.add_argument("--airframe", default="px4-sih", metavar="NAME|FILE",
                   help=f"multirotor airframe: {', '.join(AIRFRAMES)} (default px4-sih) or a JSON/TOML "
                        "file of rotorpy parameters")
    for name, what in (("mass", "mass"), ("drag", "drag coefficients"), ("motor-tau", "motor time constant"),
                       ("thrust", "thrust coefficient")):
        g.add_argument(f"--{name}-scale", type=float, default=1.0, metavar="X",
                       help=f"multirotor: true {what} = nominal times X (dimensionless, default 1)")
    g.add_argument("--wind", default="none", metavar="SPEC",
                   help="multirotor: none | constant:N,E,D (m/s) | dryden:MEAN_M_S (seeded by --seed)")
    g.add_argument("--autopilot", choices=AUTOPILOTS, default="px4",
                   help="multirotor velocity loops: px4 (PX4's cascade, hover thrust feed-forward) or pid "
                        "(derivative on the error, the vertical integrator carries the weight)")
    g.add_argument("--change", action="append", default=None, metavar="T:KEY=VALUE[,KEY=VALUE...]",
                   help="change the vehicle in flight (repeatable): from T s after the vehicle was first "
                        "armed, on its own clock (simulated time, lockstep or real time), at the first step "
                        "at or after T, the true KEY becomes VALUE; the autopilot keeps the nominal "
                        "parameters. multirotor keys: " + ", ".join(CHANGE_KEYS["multirotor"][:-1])
                        + " (factors > 0 on the NOMINAL airframe, replacing --mass-scale etc., not "
                        "multiplying them), wind (as --wind takes it); linear keys: alpha (A1,...,AV, the "
                        "polytope point held from then on). E.g. 20:mass_scale=0.7 (a dropped payload), "
                        "30:thrust_scale=0.8,wind=constant:3,0,0")
