"""Configuration of the mock vehicle, validated once, here."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from mavwire import Endpoint, Link, parse_url
from rrlqr.validation import as_positive_scalar
from rrlqr.vehicles import VehicleModel

from ._alpha import AlphaSource
from ._limits import Limits
from ._plant_options import PlantOptions

__all__ = ["MockConfig"]

Speed = Literal["realtime", "fast"]
Failsafe = Literal["hold", "land"]
DatalinkLossAction = Literal["land", "hold", "none"]

#: The link of a config that names none: PX4 SITL's layout (the vehicle sends to a listening client).
DEFAULT_URL = "udpout://127.0.0.1:14540"

#: Highest telemetry rate, Hz.
MAX_RATE_HZ = 250.0


def _noise(name: str, value: float | tuple[float, ...] | np.ndarray) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(8, float(a))
    if a.shape != (8,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name} must be a number >= 0 or 8 numbers >= 0 (one per state), got {value!r}")
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class MockConfig:
    """Everything the mock vehicle needs to know.

    Attributes
    ----------
    url : str or None
        One link, as a URL of :func:`sitl_mock.parse_url` (``udpin``, ``udpout``, ``tcpin``, ``tcpout``,
        ``serial``); default ``udpout://127.0.0.1:14540``, PX4 SITL's layout. Give ``url`` or ``links``.
    links : sequence of str or Link
        Several links at once, as PX4's MAVLink instances (e.g. a ground-station link and an offboard
        link): URLs, or link objects such as one end of :func:`sitl_mock.link_pair`. Each link has its own
        telemetry stream and stream intervals; commands are answered on the link they came from.
    model : str or VehicleModel
        ``"px4"`` (default), ``"quadrotor"``, a model file (JSON/TOML, n = 8, m = 4, vehicle state layout,
        setpoints in m/s) or a :class:`rrlqr.vehicles.VehicleModel`.
    rate_hz : float
        Rate of LOCAL_POSITION_NED and ATTITUDE, Hz, in (0, 250]. In fast mode telemetry goes out at most
        once per model step.
    seed : int
        Seeds the random alpha and the noise generators.
    alpha : str or AlphaSource
        ``"random"`` (default), ``"fixed[:a1,...,aV]"``, ``"script:FILE"`` or an :class:`AlphaSource`.
    offboard_loss_timeout_s : float
        PX4's COM_OF_LOSS_T: setpoint silence after which OFFBOARD is left, s.
    failsafe : {"hold", "land"}
        Action on offboard loss (PX4's COM_OBL_RC_ACT 5 Hold or 4 Land).
    datalink_loss_timeout_s : float
        PX4's COM_DL_LOSS_T (default 10 s, at most 300): silence of every link (no setpoint, no heartbeat)
        after which the data-link-loss failsafe acts, s.
    datalink_loss_action : {"land", "hold", "none"}
        PX4's NAV_DLL_ACT (3 Land, the default here; 1 Hold; 0 disabled): what that failsafe does.
    speed : {"realtime", "fast"}
        Wall-clock physics or lockstep (see :mod:`sitl_mock._clock`).
    fast_idle_s : float or None
        Fast mode: wall time per step while the vehicle steps by itself, s. It steps by itself only once no
        setpoint has come for 0.5 s of wall time (or ``fast_idle_s`` if longer): until then it waits for a
        late controller (see :class:`sitl_mock.Lockstep`). Default (None): one model period; and 1/20 of it,
        after a wait of twice the last gap between setpoints (one period to 0.5 s), for a vehicle that flies
        itself after a controller flew it (armed, in Hold or Land after OFFBOARD, in the air or landed from
        it) while its clock stays within half of COM_DL_LOSS_T of the last sign of life of a link, with
        COM_DL_LOSS_T at least 4 s (see :meth:`sitl_mock.MockVehicle._lockstep_pace`).
    process_noise_std : float or 8 floats
        Standard deviation of the noise added to the state after each step, per state (units of the state,
        per step). A single number applies to the four velocity states only. Linear plant only (the
        multirotor has wind instead).
    measurement_noise_std : float or 8 floats
        Standard deviation of the noise on reported values, per state; a single number applies to all.
    log_path : str or Path or None
        CSV log of every step (sim time, state, setpoint, mode).
    limits : Limits
        Setpoint limits.
    allow_remote : bool
        Allow a non-loopback host in ``url`` and ``links``.
    preflight_failure : str or None
        If set, every arming request is DENIED with ``"Arming denied: <text>"`` in STATUSTEXT, as PX4 does
        when a preflight check fails (for testing a client's handling of a refused arm).
    history_len : int
        Number of steps kept in :attr:`MockVehicle.history` (0 disables it).
    home : (lat_deg, lon_deg, alt_m)
        Geodetic position of the local origin (default PX4 SITL's home), for GLOBAL_POSITION_INT and
        HOME_POSITION; altitude AMSL.
    system_id : int
        MAVLink system id (component id is always 1, the autopilot).
    plant : PlantOptions or str
        What flies (:class:`sitl_mock.Plant`): the uncertain model itself (``"linear"``, default), a
        rigid-body multirotor behind a PX4-style controller, with its airframe, scalings and wind
        (``"multirotor"``), or a plant of your own (``"package.module:factory"``, the factory imported when
        the vehicle is made and called with a :class:`sitl_mock.PlantContext`); a string stands for
        ``PlantOptions(kind=string)``. Read back as a :class:`PlantOptions`. (A plant object, or a factory
        that is not importable by name, goes to ``MockVehicle(config, plant=...)`` instead.)
    """

    url: str | None = None
    links: tuple[str | Link, ...] = ()
    model: str | VehicleModel = "px4"
    rate_hz: float = 50.0
    seed: int = 0
    alpha: str | AlphaSource = "random"
    offboard_loss_timeout_s: float = 1.0
    failsafe: Failsafe = "hold"
    datalink_loss_timeout_s: float = 10.0
    datalink_loss_action: DatalinkLossAction = "land"
    speed: Speed = "realtime"
    fast_idle_s: float | None = None
    process_noise_std: float | tuple[float, ...] = 0.0
    measurement_noise_std: float | tuple[float, ...] = 0.0
    log_path: str | Path | None = None
    limits: Limits = field(default_factory=Limits)
    allow_remote: bool = False
    preflight_failure: str | None = None
    history_len: int = 10_000
    home: tuple[float, float, float] = (47.397742, 8.545594, 488.0)
    system_id: int = 1
    plant: PlantOptions | str = "linear"

    def __post_init__(self) -> None:
        if isinstance(self.plant, str):
            object.__setattr__(self, "plant", PlantOptions(kind=self.plant))  # type: ignore[arg-type]
        elif not isinstance(self.plant, PlantOptions):
            raise ValueError(f"plant must be 'linear', 'multirotor', 'MODULE:FACTORY' or a PlantOptions, got "
                             f"{self.plant!r}")
        if isinstance(self.links, str | Link):
            raise ValueError("links must be a sequence of URLs or links, not a single one")
        links = tuple(self.links)
        if self.url is not None and links:
            raise ValueError("give url or links, not both")
        if not links:
            links = (DEFAULT_URL if self.url is None else self.url,)
        endpoints = []
        for spec in links:
            if isinstance(spec, Link):
                endpoints.append(spec.endpoint)
            elif isinstance(spec, str):
                endpoints.append(parse_url(spec, allow_remote=self.allow_remote))
            else:
                raise ValueError(f"a link must be a URL or a sitl_mock link, got {type(spec).__name__}")
        if len({id(s) for s in links if isinstance(s, Link)}) != sum(isinstance(s, Link) for s in links):
            raise ValueError("the same link object is given twice")
        object.__setattr__(self, "links", links)
        object.__setattr__(self, "_endpoints", tuple(endpoints))
        if not isinstance(self.rate_hz, int | float) or not (0 < self.rate_hz <= MAX_RATE_HZ):
            raise ValueError(f"rate_hz must be in (0, {MAX_RATE_HZ:g}], got {self.rate_hz!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        as_positive_scalar("offboard_loss_timeout_s", self.offboard_loss_timeout_s)
        if self.failsafe not in ("hold", "land"):
            raise ValueError(f"failsafe must be 'hold' or 'land', got {self.failsafe!r}")
        if as_positive_scalar("datalink_loss_timeout_s", self.datalink_loss_timeout_s) > 300:
            raise ValueError("datalink_loss_timeout_s must be at most 300 s (PX4's range), got "
                             f"{self.datalink_loss_timeout_s}")
        if self.datalink_loss_action not in ("land", "hold", "none"):
            raise ValueError("datalink_loss_action must be 'land', 'hold' or 'none', got "
                             f"{self.datalink_loss_action!r}")
        if self.speed not in ("realtime", "fast"):
            raise ValueError(f"speed must be 'realtime' or 'fast', got {self.speed!r}")
        if self.fast_idle_s is not None and not (math.isfinite(self.fast_idle_s) and self.fast_idle_s > 0):
            raise ValueError(f"fast_idle_s must be > 0, got {self.fast_idle_s!r}")
        if not isinstance(self.limits, Limits):
            raise ValueError("limits must be a sitl_mock.Limits")
        if not isinstance(self.history_len, int) or self.history_len < 0:
            raise ValueError(f"history_len must be an integer >= 0, got {self.history_len!r}")
        if not isinstance(self.system_id, int) or not 1 <= self.system_id <= 255:
            raise ValueError(f"system_id must be in 1..255, got {self.system_id!r}")
        home = tuple(float(v) for v in self.home)
        if (len(home) != 3 or not all(math.isfinite(v) for v in home) or abs(home[0]) > 89
                or abs(home[1]) > 180):
            raise ValueError(f"home must be (lat_deg, lon_deg, alt_m) with |lat| <= 89, got {self.home!r}")
        object.__setattr__(self, "home", home)
        pn = np.asarray(self.process_noise_std, dtype=float)
        if pn.ndim == 0:
            pn = np.r_[np.full(4, float(pn)), np.zeros(4)]
        object.__setattr__(self, "_process_noise", _noise("process_noise_std", pn))
        object.__setattr__(self, "_measurement_noise",
                           _noise("measurement_noise_std", self.measurement_noise_std))

    @property
    def endpoint(self) -> Endpoint:
        """The first link's parsed URL."""
        return self._endpoints[0]  # type: ignore[attr-defined]

    @property
    def endpoints(self) -> tuple[Endpoint, ...]:
        """Every link's parsed URL, in the order of :attr:`links`."""
        return self._endpoints  # type: ignore[attr-defined]

    @property
    def process_noise(self) -> np.ndarray:
        """Per-state process noise standard deviation, shape (8,)."""
        return self._process_noise  # type: ignore[attr-defined]

    @property
    def measurement_noise(self) -> np.ndarray:
        """Per-state measurement noise standard deviation, shape (8,)."""
        return self._measurement_noise  # type: ignore[attr-defined]
