"""Which plant the mock flies: :class:`PlantOptions`, their checks, and the command line's options read back.

The options themselves are declared by :func:`mavwire.add_plant_arguments` (``--plant``, ``--airframe``,
the scalings, ``--wind``, ``--autopilot``, ``--change``), shared by ``sitl-mock`` and the ground station's
commands that embed a mock; :func:`plant_options_from_args` turns them into :class:`PlantOptions`.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, fields
from pathlib import Path

from mavwire import AIRFRAMES, AUTOPILOTS, PLANTS, plant_kind
from rrlqr.validation import as_positive_scalar, unknown_choice

from ._changes import VehicleChange, check_changes
from ._wind import parse_wind

__all__ = ["AIRFRAMES", "AUTOPILOTS", "PLANTS", "PlantOptions", "check_airframe", "check_autopilot",
           "parse_wind", "plant_options_from_args"]


@dataclass(frozen=True)
class PlantOptions:
    """Which plant the mock flies, and the multirotor's airframe, scalings, wind and autopilot style.

    Attributes
    ----------
    kind : str
        ``linear`` (default): the uncertain model itself. ``multirotor``: rotorpy's rigid body behind a
        PX4-style controller (extra ``sim``). ``MODULE:NAME``: a plant of your own, the factory ``NAME``
        (a :data:`sitl_mock.PlantFactory`) in the importable module ``MODULE``, imported when the vehicle
        is made.
    airframe : str
        ``px4-sih`` (default), ``hummingbird``, ``crazyflie`` or a JSON/TOML file of rotorpy parameters.
    mass_scale, drag_scale, motor_tau_scale, thrust_scale : float
        Factors (> 0) on the true mass, drag coefficients, motor time constant and thrust coefficient; the
        controller keeps the nominal airframe.
    wind : str
        ``none``, ``constant:N,E,D`` (m/s, NED: the air's velocity) or ``dryden:MEAN_M_S`` (mean wind toward
        north with Dryden turbulence), seeded by the mock's seed.
    attitude_substeps : int
        Attitude-loop evaluations (and RK4 steps) per control period.
    autopilot : {"px4", "pid"}
        The multirotor's velocity loops: ``px4`` (default), PX4's cascade with hover thrust feed-forward, or
        ``pid``, PID loops with the derivative on the error and the weight carried by the vertical integrator.
    changes : tuple of VehicleChange or str
        Scheduled changes of the true vehicle in flight (``--change``), as ``T:KEY=VALUE[,KEY=VALUE...]``
        specs or :class:`sitl_mock.VehicleChange`; ``T`` in seconds after the first arming, keys per plant
        in :mod:`sitl_mock._changes` (multirotor: ``mass_scale``, ``thrust_scale``, ``drag_scale``,
        ``motor_tau_scale``, ``wind``; linear: ``alpha``). Read back as a tuple of
        :class:`sitl_mock.VehicleChange`.
    """

    kind: str = "linear"
    airframe: str = "px4-sih"
    mass_scale: float = 1.0
    drag_scale: float = 1.0
    motor_tau_scale: float = 1.0
    thrust_scale: float = 1.0
    wind: str = "none"
    attitude_substeps: int = 1
    autopilot: str = "px4"
    changes: tuple[VehicleChange | str, ...] = ()

    def __post_init__(self) -> None:
        try:
            plant_kind(self.kind)
        except ValueError:
            raise ValueError(f"plant must be one of {', '.join(PLANTS)} or MODULE:FACTORY, got "
                             f"{self.kind!r}") from None
        check_autopilot(self.autopilot)
        for name in ("mass_scale", "drag_scale", "motor_tau_scale", "thrust_scale"):
            object.__setattr__(self, name, as_positive_scalar(name.replace("_", "-"), getattr(self, name)))
        if not isinstance(self.airframe, str | Path) or not str(self.airframe):
            raise ValueError(f"airframe must be a name or a file, got {self.airframe!r}")
        object.__setattr__(self, "airframe", check_airframe(str(self.airframe)))
        parse_wind(self.wind)
        if not isinstance(self.attitude_substeps, int) or not 1 <= self.attitude_substeps <= 20:
            raise ValueError(f"attitude_substeps must be an integer in 1..20, got {self.attitude_substeps!r}")
        defaults = {f.name: f.default for f in fields(self) if f.name not in ("kind", "changes")}
        if self.kind != "multirotor" and any(getattr(self, k) != v for k, v in defaults.items()):
            raise ValueError("airframe, scalings, wind and autopilot apply to the multirotor plant "
                             "(plant 'multirotor')")
        object.__setattr__(self, "changes", check_changes(self.changes, self.kind))

    @property
    def factory(self) -> str | None:
        """The ``MODULE:NAME`` of a plant of your own, or ``None`` for a built-in plant."""
        return None if self.kind in PLANTS else self.kind


def check_airframe(spec: str) -> str:
    """``spec`` if it is one of :data:`AIRFRAMES` or names a JSON/TOML file (its contents are read later).

    Raises
    ------
    ValueError
        Anything else, with the closest airframe suggested.
    """
    if spec in AIRFRAMES or Path(spec).suffix.lower() in (".json", ".toml") or Path(spec).is_file():
        return spec
    raise unknown_choice("airframe", spec, AIRFRAMES, also="or a JSON/TOML file")


def check_autopilot(name: str) -> str:
    """``name`` if it is one of :data:`AUTOPILOTS`.

    Raises
    ------
    ValueError
        Anything else, with the closest style suggested.
    """
    if not isinstance(name, str):
        raise ValueError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {name!r}")
    if name not in AUTOPILOTS:
        raise unknown_choice("autopilot", name, AUTOPILOTS)
    return name


def plant_options_from_args(args: argparse.Namespace) -> PlantOptions:
    """The :class:`PlantOptions` of parsed arguments.

    Parameters
    ----------
    args : argparse.Namespace
        From a parser set up by :func:`mavwire.add_plant_arguments`.

    Returns
    -------
    PlantOptions

    Raises
    ------
    ValueError
        A bad value (scale <= 0, wind form, a ``--change``), or multirotor options with another ``--plant``.
    """
    return PlantOptions(kind=args.plant, airframe=args.airframe, mass_scale=args.mass_scale,
                        drag_scale=args.drag_scale, motor_tau_scale=args.motor_tau_scale,
                        thrust_scale=args.thrust_scale, wind=args.wind, autopilot=args.autopilot,
                        changes=tuple(getattr(args, "change", None) or ()))
