"""sitl_mock: a MAVLink vehicle that flies the uncertain polytopic model with PX4's offboard semantics.

A ground station, MAVSDK or a pymavlink script cannot tell it from a small PX4 quadrotor in offboard mode;
its motion is ``x_{k+1} = F(alpha_k) x_k + G(alpha_k) u_k`` stepped by :meth:`rrlqr.PolytopicModel.step`.

* :class:`MockVehicle` (async context manager) and :func:`run_in_thread` (for synchronous code) run it;
  :meth:`MockVehicle.truth`, :attr:`MockVehicle.counters` and :attr:`MockVehicle.history` read it.
* ``speed="realtime"``: physics at the model's dt on the wall clock. ``speed="fast"`` (lockstep): one model
  step per setpoint received, telemetry due at the new simulated time sent at once, and a step of its own
  after one model period of wall time without a setpoint. Every timestamp and timeout (time_boot_ms,
  heartbeat, COM_OF_LOSS_T, the setpoint stream required before OFFBOARD) is in simulated time.
* Links: the link layer of :mod:`mavwire`, which the pilot's pymavlink transport uses too (re-exported
  here): MAVSDK's URL forms ``udpin``, ``udpout``, ``tcpin``, ``tcpout``, ``serial`` (:func:`parse_url`,
  :func:`create_link`), and :func:`link_pair`, two connected in-process ends carrying MAVLink bytes without
  a socket. A vehicle may have several links at once (``MockConfig(links=...)``), each with its own
  telemetry stream. PX4's modes (:class:`FlightMode`) and the lockstep mark are :mod:`mavwire`'s too.
* Protocol, modes and physics: :mod:`sitl_mock._mock`, :mod:`sitl_mock._vehicle`, :mod:`sitl_mock._clock`.
* Plants: the physics behind the state machine, through the public protocol :class:`Plant` (what each
  method means, units, frames, shapes: :mod:`sitl_mock._plant`). ``MockConfig(plant="linear")`` (default)
  flies the model itself (:class:`LinearPlant`); ``plant="multirotor"`` or a :class:`PlantOptions` flies
  rotorpy's rigid-body quadrotor behind a PX4-style controller (:mod:`sitl_mock._multirotor`, extra
  ``sim``); ``plant="package.module:factory"`` (``sitl-mock --plant package.module:factory``) or
  ``MockVehicle(config, plant=...)`` a plant of your own (an object, or a :data:`PlantFactory` called with
  a :class:`PlantContext`). Every plant gets the same modes, rules, failsafes and landing detector.
* Changes in flight: ``PlantOptions(changes=...)`` (``--change T:KEY=VALUE``, :func:`parse_change`,
  :class:`VehicleChange`) make the true vehicle of a built-in plant differ from the nominal one from ``T`` s
  after arming on (:mod:`sitl_mock._changes`); the plant lists them in ``applied_changes`` and the mock
  announces them in STATUSTEXT.

>>> from sitl_mock import MockConfig, MockVehicle                    # doctest: +SKIP
>>> async with MockVehicle(MockConfig(url="udpin://127.0.0.1:0", speed="fast")) as vehicle:
...     vehicle.address, vehicle.truth().mode
"""

from mavwire import (
    LOCKSTEP_MARK,
    Channel,
    Endpoint,
    FlightMode,
    InProcessLink,
    LandedState,
    Link,
    StreamFramer,
    add_plant_arguments,
    create_link,
    link_pair,
    mode_from_px4,
    parse_url,
)

from ._alpha import AlphaSource, FixedAlpha, RandomAlpha, ScriptedAlpha, parse_alpha
from ._changes import CHANGE_KEYS, VehicleChange, parse_change
from ._clock import Lockstep, RealTime
from ._config import MockConfig
from ._limits import Limits
from ._linear import LinearPlant
from ._mock import MockVehicle, run_in_thread
from ._plant import Plant, PlantContext, PlantFactory, PlantSetpoint, StepResult, resting_on_ground
from ._plant_options import AIRFRAMES, AUTOPILOTS, PLANTS, PlantOptions, plant_options_from_args
from ._plants import MissingExtraError, load_plant_factory, make_plant
from ._vehicle import (
    HistoryEntry,
    OffboardSetpoint,
    SetpointVerdict,
    Truth,
    parse_position_target,
    resolve_vehicle,
)

__all__ = [
    "AIRFRAMES",
    "AUTOPILOTS",
    "CHANGE_KEYS",
    "LOCKSTEP_MARK",
    "PLANTS",
    "AlphaSource",
    "Channel",
    "Endpoint",
    "FixedAlpha",
    "FlightMode",
    "HistoryEntry",
    "InProcessLink",
    "LandedState",
    "Limits",
    "LinearPlant",
    "Link",
    "Lockstep",
    "MissingExtraError",
    "MockConfig",
    "MockVehicle",
    "OffboardSetpoint",
    "Plant",
    "PlantContext",
    "PlantFactory",
    "PlantOptions",
    "PlantSetpoint",
    "RandomAlpha",
    "RealTime",
    "ScriptedAlpha",
    "SetpointVerdict",
    "StepResult",
    "StreamFramer",
    "Truth",
    "VehicleChange",
    "add_plant_arguments",
    "create_link",
    "link_pair",
    "load_plant_factory",
    "make_plant",
    "mode_from_px4",
    "parse_alpha",
    "parse_change",
    "parse_position_target",
    "parse_url",
    "plant_options_from_args",
    "resolve_vehicle",
    "resting_on_ground",
    "run_in_thread",
]
