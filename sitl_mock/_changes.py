"""Scheduled changes of the vehicle in flight (``--change T:KEY=VALUE[,KEY=VALUE...]``).

A change makes the *true* vehicle differ from the nominal one from a given time on, while the autopilot
keeps its nominal parameters (hover thrust, gains, allocation): what a dropped payload, a damaged propeller
or a gust front does to a real vehicle, for comparing a controller that follows the vehicle with fixed
gains.

The clock
    ``T`` counts seconds of the vehicle's own simulated clock from its *first arming*: the step at which a
    plant first runs armed starts at 0 and every plant step adds the control period ``dt`` (so
    ``T = steps since arming x dt``). It is the mock's clock, in lockstep (``--speed fast``, ``offboard fly
    --fast``) as in real time (where it follows the wall clock, paused only when the mock stalls). A later
    disarm does not stop it and a re-arm does not restart it. A change takes effect at the start of the
    first plant step whose clock is at or after ``T`` (deterministic in lockstep); several due at once are
    applied in time order, the command line's order at equal times.

The values
    A value *replaces* the true parameter's scale relative to the airframe's NOMINAL parameters (the
    controller's); it does not multiply the current one: ``--mass-scale 1.2 --change 20:mass_scale=0.7``
    flies 1.2 times the nominal mass until 20 s, 0.7 times after. Keys by plant (:data:`CHANGE_KEYS`):

    ===================  ===========  =====================================================================
    key                  plant        value
    ===================  ===========  =====================================================================
    ``mass_scale``       multirotor   true mass = nominal times this (> 0; inertia unchanged: a payload)
    ``thrust_scale``     multirotor   true rotor thrust coefficient ``k_eta`` = nominal times this (> 0)
    ``drag_scale``       multirotor   true parasitic and rotor drag = nominal times this (> 0)
    ``motor_tau_scale``  multirotor   true motor time constant = nominal times this (> 0)
    ``wind``             multirotor   a new wind, as ``--wind`` takes it (``none``, ``constant:N,E,D`` m/s,
                                      ``dryden:MEAN_M_S``)
    ``alpha``            linear       the polytope point ``A1,...,AV`` (``fixed:A1,...,AV`` too) held from
                                      then on, as ``--alpha fixed:...``, in place of the ``--alpha`` source
    ===================  ===========  =====================================================================

A plant records what it applied in ``applied_changes`` (``(clock_s, {key: value})`` per change) and the mock
announces each one in a STATUSTEXT (severity NOTICE): ``vehicle change at 20.00 s: mass_scale 0.70``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from mavwire import CHANGE_ANNOUNCEMENT, CHANGE_KEYS  # the keys a --change may set, per built-in plant
from rrlqr.validation import as_positive_scalar, check_keys

from ._wind import parse_wind

__all__ = ["CHANGE_KEYS", "ChangeSchedule", "VehicleChange", "change_lines", "check_changes",
           "describe_times", "parse_change"]

#: The multirotor's keys that are factors on nominal parameters (:func:`sitl_mock._multirotor.load_airframe`).
SCALE_KEYS = ("mass_scale", "thrust_scale", "drag_scale", "motor_tau_scale")

_TOLERANCE_S = 1e-9
_SIMPLEX_TOL = 1e-6
# a comma that starts the next KEY=VALUE (a wind or an alpha value has commas of its own)
_PAIR_SEPARATOR = re.compile(r",(?=\s*[A-Za-z_]\w*\s*=)")

Value = float | str | tuple[float, ...]


@dataclass(frozen=True)
class VehicleChange:
    """One scheduled change: from ``time_s`` after arming, the values of ``items``.

    Attributes
    ----------
    time_s : float
        Seconds of the vehicle's clock after its first arming (see the module documentation), >= 0.
    items : tuple of (str, value)
        The keys and their checked values, in the order given: a float for a ``*_scale`` (> 0,
        dimensionless), the wind spec (str) for ``wind``, the weights (tuple of floats on the simplex) for
        ``alpha``.
    spec : str
        The text it was read from, for messages.
    """

    time_s: float
    items: tuple[tuple[str, Value], ...]
    spec: str = ""

    @property
    def values(self) -> dict[str, Value]:
        """The items as a dict (a copy)."""
        return dict(self.items)


def _check_plant(plant: str) -> None:
    if plant not in CHANGE_KEYS:
        raise ValueError(f"--change applies to the built-in plants ({', '.join(CHANGE_KEYS)}), not to "
                         f"{plant!r}: a plant of your own takes no scheduled change")


def _error(spec: str, what: str) -> ValueError:
    return ValueError(f"--change {spec!r}: {what}")


def _value(spec: str, key: str, text: str) -> Value:
    if key in SCALE_KEYS:
        try:
            return as_positive_scalar(key, float(text))
        except ValueError:
            raise _error(spec, f"{key} must be a finite number > 0 (a factor on the nominal), got "
                               f"{text!r}") from None
    if key == "wind":
        try:
            parse_wind(text)
        except ValueError as exc:
            raise _error(spec, str(exc)) from None
        return text.strip()
    # alpha: the weights of a fixed polytope point, as --alpha fixed: takes them
    body = text.strip()
    body = body[len("fixed:"):] if body.startswith("fixed:") else body
    try:
        weights = tuple(float(v) for v in body.split(","))
    except ValueError:
        weights = ()
    if (not weights or not all(math.isfinite(w) and w >= 0 for w in weights)
            or abs(sum(weights) - 1.0) > _SIMPLEX_TOL):
        raise _error(spec, f"alpha must be the weights A1,...,AV of a polytope point (non-negative, summing "
                           f"to 1), got {text!r}")
    return weights


def parse_change(spec: str, plant: str = "multirotor") -> VehicleChange:
    """One ``--change`` of the built-in plant ``plant``, ``T:KEY=VALUE[,KEY=VALUE...]``.

    Parameters
    ----------
    spec : str
        ``T`` in seconds after the vehicle's first arming (>= 0), then ``KEY=VALUE`` pairs separated by
        commas; a value may hold commas of its own (``20:wind=constant:3,0,0,mass_scale=0.7``).
    plant : {"multirotor", "linear"}
        Whose keys are accepted (:data:`CHANGE_KEYS`).

    Returns
    -------
    VehicleChange

    Raises
    ------
    ValueError
        One line starting ``--change 'SPEC':``: a bad form or time, a key given twice, a key the plant
        does not accept (with the keys it accepts), or a bad value.

    Examples
    --------
    >>> parse_change("20:mass_scale=0.7,wind=constant:3,0,0").items
    (('mass_scale', 0.7), ('wind', 'constant:3,0,0'))
    """
    if not isinstance(spec, str):
        raise ValueError(f"--change must be a string T:KEY=VALUE[,KEY=VALUE...], got {spec!r}")
    _check_plant(plant)
    head, colon, rest = spec.partition(":")
    try:
        time_s = float(head)
    except ValueError:
        time_s = math.nan
    if not colon or not rest.strip():
        raise _error(spec, "expected T:KEY=VALUE[,KEY=VALUE...] (T in s after arming)")
    if not math.isfinite(time_s) or time_s < 0:
        raise _error(spec, f"T must be a number of seconds >= 0 after arming, got {head!r}")
    pairs: dict[str, str] = {}
    for part in _PAIR_SEPARATOR.split(rest):
        key, eq, text = part.partition("=")
        key = key.strip()
        if not eq or not key or not text.strip():
            raise _error(spec, f"expected KEY=VALUE, got {part!r}")
        if key in pairs:
            raise _error(spec, f"{key} is given twice")
        pairs[key] = text
    check_keys(pairs, CHANGE_KEYS[plant], where=f"--change {spec!r} for the {plant} plant")
    items = tuple((key, _value(spec, key, text)) for key, text in pairs.items())
    return VehicleChange(time_s, items, spec)


def check_changes(changes: Iterable[VehicleChange | str], plant: str) -> tuple[VehicleChange, ...]:
    """``changes`` (specs or :class:`VehicleChange`) as changes of the built-in plant ``plant``.

    Raises
    ------
    ValueError
        As :func:`parse_change`; a :class:`VehicleChange` is checked for the plant's keys.
    """
    if isinstance(changes, str | VehicleChange):
        changes = (changes,)
    out = []
    for change in changes:
        if isinstance(change, VehicleChange) and not change.spec:  # made in code: its keys are checked
            _check_plant(plant)
            check_keys(change.values, CHANGE_KEYS[plant],
                       where=f"the change at {change.time_s:g} s for the {plant} plant")
        elif isinstance(change, VehicleChange):
            change = parse_change(change.spec, plant)
        elif isinstance(change, str):
            change = parse_change(change, plant)
        else:
            raise ValueError(f"--change must be T:KEY=VALUE[,KEY=VALUE...], got {change!r}")
        out.append(change)
    return tuple(out)


def _number(v: float) -> str:
    text = f"{v:.2f}"
    return text if float(text) == v else f"{v:g}"


def _describe(key: str, value: Any) -> str:
    if isinstance(value, float):
        return f"{key} {_number(value)}"
    if isinstance(value, tuple):
        return f"{key} {','.join(_number(float(v)) for v in value)}"
    return f"{key} {value}"


def change_lines(time_s: float, values: dict[str, Any]) -> list[str]:
    """The STATUSTEXT lines announcing a change applied at ``time_s`` (s after arming), one per key (a
    STATUSTEXT holds 50 characters: a long value, such as an alpha of many vertices, is cut there):
    ``vehicle change at 20.00 s: mass_scale 0.70``."""
    return [f"{CHANGE_ANNOUNCEMENT}{time_s:.2f} s: {_describe(k, v)}" for k, v in values.items()]


def describe_times(changes: Sequence[VehicleChange]) -> str:
    """``"change at 20 s after arming"`` / ``"changes at 20, 30 s after arming"``; ``""`` for none."""
    if not changes:
        return ""
    times = ", ".join(f"{t:g}" for t in sorted(c.time_s for c in changes))
    return f"change{'s' if len(changes) > 1 else ''} at {times} s after arming"


class ChangeSchedule:
    """The changes of one plant, due on the vehicle's clock after its first arming.

    Parameters
    ----------
    changes : sequence of VehicleChange

    Attributes
    ----------
    applied : list of (float, dict)
        Each change applied: the clock at the start of the step it took effect in (s after arming) and
        its values.
    """

    def __init__(self, changes: Sequence[VehicleChange] = ()) -> None:
        self._pending = sorted(changes, key=lambda c: c.time_s)  # stable: the given order at equal times
        self._steps: int | None = None  # plant steps since the first arming
        self.applied: list[tuple[float, dict[str, Value]]] = []

    def due(self, armed: bool, dt: float) -> list[VehicleChange]:
        """Call once at the start of every plant step: the changes that take effect in it (recorded).

        Parameters
        ----------
        armed : bool
            Whether the vehicle is armed in this step (the clock starts at the first armed step).
        dt : float
            The step, s.
        """
        if self._steps is None:
            if not armed:
                return []
            self._steps = 0
        now = self._steps * dt
        self._steps += 1
        out = []
        while self._pending and self._pending[0].time_s <= now + _TOLERANCE_S:
            change = self._pending.pop(0)
            out.append(change)
            self.applied.append((now, change.values))
        return out
