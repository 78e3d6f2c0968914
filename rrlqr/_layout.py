"""Named states and inputs of a vehicle model: what each entry of ``x`` and ``u`` means on the vehicle.

Vocabulary (NED frame; ``AXIS`` is one of ``vn``, ``ve``, ``vd``, ``yaw_rate``):

==================  ==============================================================  ========
name                meaning                                                         unit
==================  ==============================================================  ========
``vn ve vd``        measured velocity north, east, down                             m/s
``yaw_rate``        measured yaw rate                                               rad/s
``north east down`` measured position                                               m
``yaw``             measured heading                                                rad
``AXIS[-j]``        the measured velocity of ``AXIS`` j samples ago (j >= 1)        m/s, rad/s
``sp_AXIS[-j]``     the velocity setpoint sent on ``AXIS`` j samples ago (j >= 1)   m/s, rad/s
==================  ==============================================================  ========

Inputs are velocity setpoints, named ``sp_vn``, ``sp_ve``, ``sp_vd``, ``sp_yaw_rate``. Every state is
known from what was sent (setpoints) and what was received (telemetry), so no estimator is needed. A layout
is valid when every velocity state has its input, every position and history entry has its velocity state
(history of setpoints: its input), and no name repeats.

The built-in layout (:data:`DEFAULT_STATES`, :data:`DEFAULT_INPUTS`) is the paper's Example 2.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["AXES", "DEFAULT_INPUTS", "DEFAULT_STATES", "POSITION_OF", "Layout", "StateName",
           "check_layout_names", "parse_state"]

#: Velocity axes in the order of the telemetry's 8-vector.
AXES = ("vn", "ve", "vd", "yaw_rate")
#: The position state that integrates each velocity axis.
POSITION_OF = {"vn": "north", "ve": "east", "vd": "down", "yaw_rate": "yaw"}
_AXIS_OF_POSITION = {p: a for a, p in POSITION_OF.items()}
DEFAULT_STATES = ("vn", "ve", "vd", "yaw_rate", "north", "east", "down", "yaw")
DEFAULT_INPUTS = ("sp_vn", "sp_ve", "sp_vd", "sp_yaw_rate")
_HISTORY = re.compile(r"^(sp_)?(vn|ve|vd|yaw_rate)\[-([1-9][0-9]*)\]$")


@dataclass(frozen=True)
class StateName:
    """A parsed state name: ``kind`` in {"velocity", "position", "setpoint"}, the axis, and the lag (samples).

    ``index`` is the axis's index (0..3) in the telemetry 8-vector for velocities (positions: ``4 + index``).
    """

    kind: str
    axis: str
    lag: int

    @property
    def index(self) -> int:
        """Axis index 0..3 (north, east, down, yaw)."""
        return AXES.index(self.axis)


def parse_state(name: str) -> StateName:
    """Parse one state name of the vocabulary (module documentation).

    Raises
    ------
    ValueError
        ``name`` is not in the vocabulary (the message names it).
    """
    if name in AXES:
        return StateName("velocity", name, 0)
    if name in _AXIS_OF_POSITION:
        return StateName("position", _AXIS_OF_POSITION[name], 0)
    m = _HISTORY.match(str(name))
    if m:
        return StateName("setpoint" if m.group(1) else "velocity", m.group(2), int(m.group(3)))
    raise ValueError(f"unknown state {name!r}: states are vn, ve, vd, yaw_rate, north, east, down, yaw, "
                     "AXIS[-j] or sp_AXIS[-j]")


@dataclass(frozen=True)
class Layout:
    """The states and inputs of a model, validated, with what it takes to form them.

    Parameters
    ----------
    states : sequence of str
        State names (vocabulary in the module documentation), length n.
    inputs : sequence of str
        Input names ``sp_AXIS``, length m.

    Attributes
    ----------
    parsed : tuple of StateName
    axes : tuple of str
        The input axes, in input order.
    history : int
        Largest lag of any state (samples of history the controller must keep).
    """

    states: tuple[str, ...]
    inputs: tuple[str, ...]
    parsed: tuple[StateName, ...] = field(init=False, repr=False, compare=False, default=())
    axes: tuple[str, ...] = field(init=False, repr=False, compare=False, default=())
    history: int = field(init=False, repr=False, compare=False, default=0)

    def __post_init__(self) -> None:
        states = tuple(str(s) for s in self.states)
        inputs = tuple(str(s) for s in self.inputs)
        object.__setattr__(self, "states", states)
        object.__setattr__(self, "inputs", inputs)
        if len(set(states)) != len(states) or len(set(inputs)) != len(inputs):
            raise ValueError("state and input names must not repeat")
        axes = []
        for name in inputs:
            if not (name.startswith("sp_") and name[3:] in AXES):
                raise ValueError(f"unknown input {name!r}: inputs are sp_vn, sp_ve, sp_vd, sp_yaw_rate")
            axes.append(name[3:])
        parsed = tuple(parse_state(s) for s in states)
        present_velocity = {p.axis for p in parsed if p.kind == "velocity" and p.lag == 0}
        for name, p in zip(states, parsed, strict=True):
            if p.kind == "velocity" and p.lag == 0 and p.axis not in axes:
                raise ValueError(f"state {name!r} has no input sp_{p.axis}")
            if p.kind == "setpoint" and p.axis not in axes:
                raise ValueError(f"state {name!r} needs the input sp_{p.axis}")
            if p.kind in ("position", "velocity") and p.axis not in present_velocity:
                raise ValueError(f"state {name!r} needs the velocity state {p.axis!r}")
        for a in axes:
            if a not in present_velocity:
                raise ValueError(f"input sp_{a} needs the velocity state {a!r}")
        object.__setattr__(self, "parsed", parsed)
        object.__setattr__(self, "axes", tuple(axes))
        object.__setattr__(self, "history", max([p.lag for p in parsed], default=0))


    @classmethod
    def default(cls) -> Layout:
        """The built-in 8-state, 4-input layout."""
        return cls(DEFAULT_STATES, DEFAULT_INPUTS)

    @property
    def n(self) -> int:
        """Number of states."""
        return len(self.states)

    @property
    def m(self) -> int:
        """Number of inputs."""
        return len(self.inputs)

    @property
    def axis_indices(self) -> np.ndarray:
        """Telemetry index (0..3) of each input axis, ``(m,)`` int."""
        return np.array([AXES.index(a) for a in self.axes], dtype=int)

    def index(self, name: str) -> int:
        """Index of state ``name``."""
        return self.states.index(name)

    def velocity_rows(self) -> np.ndarray:
        """Index of the (current) velocity state of each input axis, ``(m,)`` int."""
        return np.array([self.states.index(a) for a in self.axes], dtype=int)

    def yaw_rows(self) -> np.ndarray:
        """Indices of the states that are headings (wrapped in errors)."""
        return np.array([i for i, p in enumerate(self.parsed)
                         if p.kind == "position" and p.axis == "yaw_rate"],
                        dtype=int)

    def form(self, telemetry: np.ndarray, setpoints: np.ndarray) -> np.ndarray:
        """The model state from recent telemetry and setpoints.

        Parameters
        ----------
        telemetry : (H + 1, 8) array_like
            8-vectors ``[vn, ve, vd, yaw_rate, north, east, down, yaw]``, newest last (row ``-1`` is now,
            row ``-1 - j`` is j samples ago); ``H >= history``.
        setpoints : (H, 4) array_like
            Setpoints sent (north, east, down, yaw rate), newest last (row ``-j`` was sent j samples ago).

        Returns
        -------
        (n,) ndarray
        """
        tel = np.asarray(telemetry, dtype=float)
        sp = np.asarray(setpoints, dtype=float)
        x = np.empty(self.n)
        for i, p in enumerate(self.parsed):
            if p.kind == "position":
                x[i] = tel[-1, 4 + p.index]
            elif p.kind == "velocity":
                x[i] = tel[-1 - p.lag, p.index]
            else:
                x[i] = sp[-p.lag, p.index]
        return x

    def form_series(self, telemetry: np.ndarray, setpoints: np.ndarray) -> np.ndarray:
        """The model state at every sample of a series, as :meth:`form` gives it one sample at a time.

        Before the first sample the series is taken to have stayed at its first row (what a controller
        assumes when it starts).

        Parameters
        ----------
        telemetry : (N, 8) array_like
            Telemetry 8-vectors at ``k = 0..N-1``.
        setpoints : (N, 4) array_like
            Setpoint sent at each ``k`` (row ``k`` is sent at sample ``k``).

        Returns
        -------
        (N, n) ndarray
            Row ``k`` is ``form(telemetry[k - H..k], setpoints[k - H..k - 1])``, indices clamped at 0.
        """
        tel = np.asarray(telemetry, dtype=float)
        sp = np.asarray(setpoints, dtype=float)
        N = len(tel)
        k = np.arange(N)
        x = np.empty((N, self.n))
        for i, p in enumerate(self.parsed):
            if p.kind == "position":
                x[:, i] = tel[:, 4 + p.index]
            elif p.kind == "velocity":
                x[:, i] = tel[np.maximum(k - p.lag, 0), p.index]
            else:
                x[:, i] = sp[np.maximum(k - p.lag, 0), p.index]
        return x

    def embed(self, x: np.ndarray) -> np.ndarray:
        """The telemetry 8-vector entries this layout holds: ``(8,)`` with NaN where the layout has none."""
        out = np.full(8, np.nan)
        for v, p in zip(np.asarray(x, dtype=float), self.parsed, strict=True):
            if p.lag == 0:
                out[p.index + (4 if p.kind == "position" else 0)] = v
        return out


def check_layout_names(states: Sequence[str] | None, inputs: Sequence[str] | None, n: int,
                       m: int) -> Layout:
    """The layout named by a model file (or the default one when the file names none), sizes checked."""
    if states is None and inputs is None:
        if (n, m) != (8, 4):
            raise ValueError(f"a model with n = {n}, m = {m} must name its states and inputs "
                             "(keys 'states' and 'inputs')")
        return Layout.default()
    if states is None or inputs is None:
        raise ValueError("a model file must name both its states and its inputs, or neither")
    layout = Layout(tuple(states), tuple(inputs))
    if (layout.n, layout.m) != (n, m):
        raise ValueError(f"the model has n = {n}, m = {m} but names {layout.n} states and {layout.m} inputs")
    return layout
