"""The family of a campaign: how its vehicles differ, the trajectory they fly, the settings of the gains.

A family file (JSON or TOML, :func:`load_family`) holds :class:`Family`'s attributes, its ``[trajectory]``
table :class:`TrajectorySpec`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

from rrlqr import read_mapping
from rrlqr.validation import check_keys
from rrlqr.vehicles import VehicleModel, px4
from trajectories import Figure8

from ..flight._controller import SetpointLimits
from ..flight._supervisor import AbortLimits

__all__ = ["Family", "TrajectorySpec", "load_family"]


def _range(name: str, value: Any, *, low: float = 0.0) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"family: {name} must be [low, high], got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and low <= lo <= hi):
        raise ValueError(f"family: {name} must be finite with {low:g} <= low <= high, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class TrajectorySpec:
    """The figure-8 every flight of a campaign follows (NED, around the take-off point).

    Attributes
    ----------
    period_s : float
        Seconds per lap.
    size_x_m, size_y_m : float
        Half-widths along north and east, m.
    altitude_m : float
        Height above the take-off point, m.
    laps : int
    """

    period_s: float = 12.0
    size_x_m: float = 2.0
    size_y_m: float = 1.0
    altitude_m: float = 2.0
    laps: int = 1

    def __post_init__(self) -> None:
        for name in ("period_s", "size_x_m", "size_y_m", "altitude_m"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"family: trajectory.{name} must be a positive number, got {v!r}")
        if not isinstance(self.laps, int) or self.laps < 1:
            raise ValueError(f"family: trajectory.laps must be an integer >= 1, got {self.laps!r}")

    def build(self) -> Figure8:
        """The :class:`trajectories.Figure8`."""
        return Figure8(period_s=self.period_s, amplitude_x_m=self.size_x_m, amplitude_y_m=self.size_y_m,
                       altitude_m=self.altitude_m, laps=self.laps)


@dataclass(frozen=True)
class Family:
    """How the vehicles of a campaign differ, and how the gains are designed.

    Attributes
    ----------
    alpha : {"frozen", "switching", "mixed"}
        Linear plant: alpha frozen at one simplex point per vehicle, switching between points, or each
        vehicle one or the other with probability 1/2.
    dirichlet : float
        Concentration of the simplex points drawn (1: uniform; below 1: near the vertices, where the worst
        cases are).
    switch_interval_s : (low, high)
        Linear plant, switching alpha: time between switches, uniform in this range, s.
    process_noise_m_s : (low, high)
        Linear plant: per-step standard deviation of the velocity process noise, uniform per vehicle, m/s.
    trajectory : TrajectorySpec
    tune : bool
        Each gain controller at its own knobs, chosen by the tuner on the design polytope
        (:func:`design_gains`); ``False``: the settings below and the vehicle's weights.
    mu_closed, mu_block, beta : float
        Design settings of ``rrlqr-closed`` (Theorem 1's mu_bar) and ``rrlqr-block`` (Lemma 3's mu, beta)
        when not tuned.
    max_speed_m_s, max_vertical_speed_m_s, max_yaw_rate_rad_s : float
        Setpoint limits of every controller.
    rate_hz : float
        Control and telemetry rate, Hz.
    min_altitude_m, abort_error_m, saturation_timeout_s, divergence_floor_m : float
        The flight supervisor's limits (:class:`offboard.AbortLimits`; defaults those of ``offboard fly``).
    airframe : str
        Multirotor plant: the airframe every vehicle is scaled from (``px4-sih``, ``hummingbird``,
        ``crazyflie`` or a rotorpy parameter file).
    mass_scale, drag_scale, motor_tau_scale, thrust_scale : (low, high)
        Multirotor plant: the factors on the true mass (payload, battery), drag, motor time constant and
        thrust coefficient (battery sag, propellers), uniform per vehicle; the plant's controller keeps the
        nominal airframe.
    wind_mean_m_s : (low, high)
        Multirotor plant: mean speed of the Dryden wind toward north, uniform per vehicle, m/s.
    excite_signal : {"prbs", "chirp", "steps"}
    excite_amplitude : float
        m/s (rad/s on yaw).
    excite_duration_s : float
        Per axis, s. The design share's excitation flights (``offboard excite``).
    identify_max_order : {1, 2}
    identify_polytope : {"hull", "box"}
    identify_max_vertices : int
        Identification settings (``offboard identify``). The cap is 32, not ``identify``'s 16: the design
        share pools one confidence region per vehicle, four coefficients per second-order axis, and the hull
        of twenty such regions has about 40 vertices; cut to 16 by an outer approximation it inflated the
        north axis's gain range 0.46-1.57 to 0.21-4.42 (200 vehicles, seed 11), and the gains tuned on it
        gave up position feedback (1.31 against 4.26 1/s at 32).
    """

    alpha: Literal["frozen", "switching", "mixed"] = "mixed"
    dirichlet: float = 0.5
    switch_interval_s: tuple[float, float] = (0.5, 3.0)
    process_noise_m_s: tuple[float, float] = (0.0, 0.01)
    trajectory: TrajectorySpec = field(default_factory=TrajectorySpec)
    tune: bool = True
    mu_closed: float = 1.0
    mu_block: float = 1.0
    beta: float = 1.2
    max_speed_m_s: float = 5.0
    max_vertical_speed_m_s: float = 2.0
    max_yaw_rate_rad_s: float = 1.5
    rate_hz: float = 100.0
    min_altitude_m: float = AbortLimits.min_altitude_m
    abort_error_m: float = AbortLimits.abort_error_m
    saturation_timeout_s: float = AbortLimits.saturation_timeout_s
    divergence_floor_m: float = AbortLimits.divergence_floor_m
    airframe: str = "px4-sih"
    mass_scale: tuple[float, float] = (0.8, 1.3)
    drag_scale: tuple[float, float] = (0.5, 2.0)
    motor_tau_scale: tuple[float, float] = (0.7, 1.5)
    thrust_scale: tuple[float, float] = (0.9, 1.1)
    wind_mean_m_s: tuple[float, float] = (0.0, 4.0)
    excite_signal: str = "prbs"
    excite_amplitude: float = 0.5
    excite_duration_s: float = 6.0
    identify_max_order: int = 2
    identify_polytope: str = "hull"
    identify_max_vertices: int = 32

    def __post_init__(self) -> None:
        if self.alpha not in ("frozen", "switching", "mixed"):
            raise ValueError(f"family: alpha must be frozen, switching or mixed, got {self.alpha!r}")
        object.__setattr__(self, "switch_interval_s", _range("switch_interval_s", self.switch_interval_s,
                                                             low=1e-3))
        object.__setattr__(self, "process_noise_m_s", _range("process_noise_m_s", self.process_noise_m_s))
        for name in ("mass_scale", "drag_scale", "motor_tau_scale", "thrust_scale"):
            lo, hi = _range(name, getattr(self, name))
            if lo <= 0:
                raise ValueError(f"family: {name} must be > 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, (lo, hi))
        object.__setattr__(self, "wind_mean_m_s", _range("wind_mean_m_s", self.wind_mean_m_s))
        if self.excite_signal not in ("prbs", "chirp", "steps"):
            raise ValueError(f"family: excite_signal must be prbs, chirp or steps, got "
                             f"{self.excite_signal!r}")
        if self.identify_max_order not in (1, 2):
            raise ValueError(f"family: identify_max_order must be 1 or 2, got {self.identify_max_order!r}")
        if self.identify_polytope not in ("hull", "box"):
            raise ValueError(f"family: identify_polytope must be hull or box, got {self.identify_polytope!r}")
        least = 2 * self.identify_max_order + 1
        if not isinstance(self.identify_max_vertices, int) or self.identify_max_vertices < least:
            raise ValueError(f"family: identify_max_vertices must be an integer >= {least} (a region of "
                             f"{least - 1} coefficients per axis at identify_max_order "
                             f"{self.identify_max_order})")
        if not isinstance(self.tune, bool):
            raise ValueError(f"family: tune must be true or false, got {self.tune!r}")
        for name in ("dirichlet", "mu_closed", "mu_block", "max_speed_m_s", "max_vertical_speed_m_s",
                     "max_yaw_rate_rad_s", "rate_hz", "min_altitude_m", "abort_error_m",
                     "saturation_timeout_s", "divergence_floor_m", "excite_amplitude",
                     "excite_duration_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"family: {name} must be a positive number, got {v!r}")
        if not (isinstance(self.beta, int | float) and self.beta > 1):
            raise ValueError(f"family: beta must be > 1, got {self.beta!r}")
        if self.rate_hz > 250:
            raise ValueError("family: rate_hz must be at most 250")

    def limits(self) -> SetpointLimits:
        """The setpoint limits of every controller."""
        return SetpointLimits(self.max_speed_m_s, self.max_vertical_speed_m_s, self.max_yaw_rate_rad_s)

    def abort_limits(self) -> AbortLimits:
        """The supervisor's limits of every flight."""
        return AbortLimits(min_altitude_m=self.min_altitude_m, abort_error_m=self.abort_error_m,
                           saturation_timeout_s=self.saturation_timeout_s,
                           divergence_floor_m=self.divergence_floor_m)

    def design_model(self) -> VehicleModel:
        """The linear plant's true polytope (the built-in ``px4`` model), which its gains are designed for."""
        return px4(dt=1.0 / self.rate_hz)


#: Other names of family-file keys, suggested when a file uses them (Theorem 1's mu_bar is the closed form's).
_FAMILY_KEY_ALIASES = {"mu_bar": "mu_closed", "mu": "mu_closed"}


def load_family(path: str | Path | None) -> Family:
    """A :class:`Family` from a JSON or TOML file (keys as its attributes; ``[trajectory]`` a table), or the
    defaults for ``None``.

    Raises
    ------
    ValueError
        Unreadable file, a key that is not a :class:`Family` attribute (with the one it most likely
        means: the rule of every file of settings, :func:`rrlqr.validation.check_keys`), or a value out of
        range.
    """
    if path is None:
        return Family()
    p = Path(path)
    data = read_mapping(p, what="family file", known=[f.name for f in fields(Family)],
                        aliases=_FAMILY_KEY_ALIASES)
    where = f"the family file {p}"
    if "trajectory" in data:
        tr = data["trajectory"]
        if not isinstance(tr, dict):
            raise ValueError(f"{where}: trajectory must be a table with keys "
                             f"{', '.join(f.name for f in fields(TrajectorySpec))}")
        check_keys(tr, [f.name for f in fields(TrajectorySpec)],
                   where=f"the [trajectory] table of the family file {p}")
        data["trajectory"] = TrajectorySpec(**tr)
    for key in ("switch_interval_s", "process_noise_m_s", "mass_scale", "drag_scale", "motor_tau_scale",
                "thrust_scale", "wind_mean_m_s"):
        if key in data:
            data[key] = tuple(data[key]) if isinstance(data[key], list) else data[key]
    return Family(**data)
