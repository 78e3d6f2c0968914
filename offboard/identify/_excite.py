"""``offboard excite``: from a hover, velocity setpoints that excite the velocity loop, one axis at a time.

The excitation is a controller for :class:`offboard.Flight` (the flight of ``offboard fly``: the same
take-off, OFFBOARD entry, stale-telemetry hold, heartbeat and mode supervision, Ctrl-C landing and log), so
every safety rule of ``offboard fly`` holds. Only what is sent while tracking differs.

Per axis (in the order given), ``duration_s`` of signal, then ``gap_s`` of hover::

    setpoint(active axis) = A s(t) + k_box (p_hover - p) [+ 1/s * (the excess beyond half the box)]
    setpoint(other axes)  = k_hold (p_hover - p)                     (position hold, k_hold = 1/s)

Signals ``s(t)`` (amplitude ``A``): ``chirp`` a logarithmic sine sweep from 0.2 Hz to 2 Hz (the band of a
0.1-1 s velocity loop: below, the response is static; above, it is filtered away), ``prbs`` a maximum-length
7-bit pseudo-random binary sequence with a 0.25 s clock (flat spectrum up to about 2 Hz), ``steps`` doublets
(+A, -A, -A, +A, 2 s each, so that the position comes back). ``k_box = 0.3`` 1/s keeps the vehicle near the
hover point without shaping the response much; beyond half of the box the correction stiffens.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from rrlqr.vehicles import AXES, POSITION_OF, Layout
from trajectories import Hover

from ..flight._controller import ControlOutput, SetpointLimits
from ..transports._setpoints import VelocitySetpointNed, wrap_angle

__all__ = ["AXIS_NAMES", "ExcitationController", "excitation_signal", "parse_axes"]

Signal = Literal["chirp", "prbs", "steps"]

#: Axis names accepted on the command line: positions (as the issue's `--axes north,east,down,yaw`) or the
#: velocity names of the model vocabulary.
AXIS_NAMES = {"north": "vn", "east": "ve", "down": "vd", "yaw": "yaw_rate",
              "vn": "vn", "ve": "ve", "vd": "vd", "yaw_rate": "yaw_rate"}

_K_BOX = 0.3  # 1/s
_K_HOLD = 1.0  # 1/s
_CHIRP_HZ = (0.2, 2.0)
_PRBS_CLOCK_S = 0.25
_STEP_S = 2.0


def parse_axes(text: str) -> list[str]:
    """``"north,east"`` or ``"vn,ve"`` -> ``["vn", "ve"]``; raises ``ValueError`` naming an unknown axis."""
    out = []
    for name in (p.strip() for p in text.split(",") if p.strip()):
        if name not in AXIS_NAMES:
            raise ValueError(f"unknown axis {name!r}: choose from north, east, down, yaw (or vn, ve, vd, "
                             "yaw_rate)")
        if AXIS_NAMES[name] in out:
            raise ValueError(f"axis {name!r} given twice")
        out.append(AXIS_NAMES[name])
    if not out:
        raise ValueError("no axis given")
    return out


def _prbs_bits(n: int, seed: int) -> np.ndarray:
    """``n`` bits of the maximum-length 7-bit LFSR x^7 + x^6 + 1, started from a seed-chosen state."""
    state = (seed % 127) + 1
    bits = np.empty(n, dtype=bool)
    for i in range(n):
        bit = ((state >> 6) ^ (state >> 5)) & 1
        state = ((state << 1) | bit) & 0x7F
        bits[i] = bool(bit)
    return bits


def excitation_signal(kind: Signal, t_s: np.ndarray, duration_s: float, *, seed: int = 0) -> np.ndarray:
    """Unit-amplitude excitation ``s(t)`` for ``0 <= t < duration_s`` (zero outside), shape of ``t_s``.

    Parameters
    ----------
    kind : {"chirp", "prbs", "steps"}
    t_s : array_like
        Times from the start of the axis's slot, s.
    duration_s : float
        Length of the slot, s.
    seed : int
        Chooses the PRBS's starting state.
    """
    t = np.asarray(t_s, dtype=float)
    inside = (t >= 0) & (t < duration_s)
    if kind == "chirp":
        f0, f1 = _CHIRP_HZ
        k = math.log(f1 / f0) / duration_s
        phase = 2 * math.pi * f0 * (np.expm1(k * np.clip(t, 0, duration_s)) / k)
        s = np.sin(phase)
    elif kind == "prbs":
        n = math.ceil(duration_s / _PRBS_CLOCK_S) + 1
        bits = _prbs_bits(n, seed)
        idx = np.clip((t // _PRBS_CLOCK_S).astype(int), 0, n - 1)
        s = np.where(bits[idx], 1.0, -1.0)
    elif kind == "steps":
        pattern = np.array([1.0, -1.0, -1.0, 1.0])
        idx = np.clip((t // _STEP_S).astype(int), 0, None) % 4
        s = pattern[idx]
    else:
        raise ValueError(f"unknown signal {kind!r}: choose chirp, prbs or steps")
    return np.where(inside, s, 0.0)


@dataclass(frozen=True)
class _Slot:
    axis: int
    start_s: float


class ExcitationController:
    """Excitation setpoints around a hover point, one axis after the other (a controller for ``Flight``).

    Parameters
    ----------
    axes : list of str
        Axes to excite, ``vn, ve, vd, yaw_rate``, in order.
    signal : {"chirp", "prbs", "steps"}
    amplitude : float
        Signal amplitude, m/s (rad/s on yaw).
    duration_s : float
        Signal per axis, s.
    box_m : float
        Half-width of the box around the hover point, m.
    altitude_m : float
        Hover height above the take-off point, m.
    dt : float
        Control period, s.
    limits : SetpointLimits, optional
    seed : int
        PRBS starting state.
    gap_s : float
        Hover between two axes (and before the first), s.

    Attributes
    ----------
    trajectory : Hover
        The hover point (for the flight's take-off height and duration).
    box_m, altitude_m : float
        As given, m.
    """

    def __init__(self, axes: list[str], *, signal: Signal = "prbs", amplitude: float = 0.5,
                 duration_s: float = 20.0, box_m: float = 2.0, altitude_m: float = 2.0, dt: float = 0.01,
                 limits: SetpointLimits | None = None, seed: int = 0, gap_s: float = 1.0) -> None:
        for name, v in (("amplitude", amplitude), ("duration", duration_s), ("box", box_m),
                        ("altitude", altitude_m), ("dt", dt)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"--{name} must be a positive number, got {v}")
        excitation_signal(signal, np.zeros(1), 1.0)  # rejects an unknown signal
        self.limits = limits or SetpointLimits()
        lim = self.limits
        for a in axes:
            cap = {"vn": lim.horizontal_speed_m_s, "ve": lim.horizontal_speed_m_s,
                   "vd": lim.vertical_speed_m_s, "yaw_rate": lim.yaw_rate_rad_s}[a]
            if amplitude > 0.5 * cap:
                raise ValueError(f"--amplitude {amplitude:g} is more than half the setpoint limit {cap:g} on "
                                 f"axis {a}: lower it (or raise the limit)")
        self.axes = list(axes)
        self.signal: Signal = signal
        self.amplitude = float(amplitude)
        self.duration_s = float(duration_s)
        self.box_m = float(box_m)
        self.altitude_m = float(altitude_m)
        self.seed = int(seed)
        self.dt = float(dt)
        self.slots = [_Slot(AXES.index(a), gap_s + i * (duration_s + gap_s)) for i, a in enumerate(axes)]
        total = gap_s + len(axes) * (duration_s + gap_s)
        self.trajectory = Hover(position_m=(0.0, 0.0, -altitude_m), duration_s=total)
        self.origin_ned_m = np.zeros(3)
        self.start_time_s = 0.0

    def reach_m(self) -> tuple[float, float]:
        """How far the excitation means to take the vehicle from the take-off point, m.

        The box around the hover point, taken on every axis whether excited or not (each axis is excited
        alone, so the box's half-width is the reach): ``box_m`` horizontally, and ``altitude_m + box_m`` of
        height.

        Returns
        -------
        (horizontal_m, height_m) : tuple of float
            For :meth:`offboard.Geofence.check_plan`.
        """
        return self.box_m, self.altitude_m + self.box_m

    def hold_gains(self, layout: Layout) -> dict[str, np.ndarray]:
        """The linear feedbacks the excitation switches between, as gains ``u = K x`` in ``layout``.

        ``x = s - s_hover`` (the layout's states); only position states are fed back (``-k`` on each input
        axis whose position is in the layout): every axis at ``k_hold`` (between the slots), then for each
        excited axis ``k_box`` inside half the box and ``k_box + k_hold`` beyond it (the others at
        ``k_hold``). The excitation signal itself is open loop.

        Returns
        -------
        dict of str to (m, n) ndarray
            Gain per regime, named (``"hover"``, ``"vn excited"``, ``"vn beyond half the box"``, ...).
        """
        def gain(active: str | None, k_active: float) -> np.ndarray:
            K = np.zeros((layout.m, layout.n))
            for i, axis in enumerate(layout.axes):
                pos = POSITION_OF[axis]
                if pos in layout.states:
                    K[i, layout.states.index(pos)] = -(k_active if axis == active else _K_HOLD)
            return K

        out = {f"hover, {_K_HOLD:g} 1/s": gain(None, _K_HOLD)}
        for axis in self.axes:
            out[f"{axis} excited, {_K_BOX:g} 1/s"] = gain(axis, _K_BOX)
            out[f"{axis} beyond half the box, {_K_BOX + _K_HOLD:g} 1/s"] = gain(axis, _K_BOX + _K_HOLD)
        return out

    def hold_text(self) -> str:
        """The position hold in words (the feedback :meth:`hold_gains` describes)."""
        return (f"{_K_HOLD:g} 1/s on every position; the excited axis {_K_BOX:g} 1/s within "
                f"{0.5 * self.box_m:g} m of the hover point, {_K_BOX + _K_HOLD:g} 1/s beyond")

    def describe_control(self) -> dict[str, object]:
        """Which setpoint axes the excitation drives and which are held, and by what law (the summaries'
        ``control``, as :func:`offboard.cli.describe_control` gives it for a gain).

        Returns
        -------
        dict
            ``excited_axes`` (north, east, down, yaw; each in its own slot), ``held_axes`` (the axes never
            excited), ``hold_gain_1_s`` (1/s) and ``text``, the line the summaries print.
        """
        excited = [POSITION_OF[a] for a in self.axes]
        held = [POSITION_OF[a] for a in AXES if a not in self.axes]
        text = (f"excitation on {', '.join(excited)}, one axis at a time: A s(t) + k (p_hover - p), k = "
                f"{_K_BOX:g} 1/s ({_K_BOX + _K_HOLD:g} 1/s beyond {0.5 * self.box_m:g} m); every axis "
                "outside its slot" + (f", and {', '.join(held)} throughout," if held else "")
                + f" held by position hold k (p_hover - p), k = {_K_HOLD:g} 1/s; no model gain")
        return {"excited_axes": excited, "held_axes": held, "hold_gain_1_s": _K_HOLD, "text": text}

    def reference_state(self, t_s: float) -> np.ndarray:
        """The hover state (8,) (origin added): zero velocities, the hover point, yaw 0."""
        s = np.zeros(8)
        s[4:7] = np.asarray(self.trajectory.sample(0.0).position_m) + self.origin_ned_m
        return s

    def excitation(self, t_s: float) -> np.ndarray:
        """The signal part of the setpoint (4,) at trajectory time ``t_s`` (s)."""
        out = np.zeros(4)
        for slot in self.slots:
            out[slot.axis] += self.amplitude * float(
                excitation_signal(self.signal, np.array([t_s - slot.start_s]), self.duration_s,
                                  seed=self.seed + slot.axis)[0])
        return out

    def update(self, t_s: float, measured: np.ndarray) -> ControlOutput:
        """Setpoint for the measured state ``s (8,)`` at controller time ``t_s`` (s)."""
        s = np.asarray(measured, dtype=float)
        if s.shape != (8,) or not np.all(np.isfinite(s)):
            raise ValueError("measured state must be 8 finite numbers")
        t = float(t_s) - self.start_time_s
        ref = self.reference_state(t)
        err = s - ref
        err[7] = float(wrap_angle(err[7]))
        offset = -err[4:8]  # hover point minus position (north, east, down, yaw)
        exc = self.excitation(t)
        active = np.zeros(4, dtype=bool)
        for slot in self.slots:
            active[slot.axis] |= 0.0 <= t - slot.start_s < self.duration_s
        gain = np.where(active, _K_BOX, _K_HOLD)
        excess = np.sign(offset) * np.maximum(np.abs(offset) - 0.5 * self.box_m, 0.0)
        sp = exc + gain * offset + np.where(active, _K_HOLD * excess, 0.0)
        limited, saturated = self.limits.apply(sp)
        return ControlOutput(VelocitySetpointNed(*map(float, limited)), ref, err, sp, saturated)
