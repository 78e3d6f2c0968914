"""Making the plant a mock vehicle flies: a built-in one from :class:`PlantOptions`, or one of your own.

* ``linear`` (the default): :class:`sitl_mock.LinearPlant`, the uncertain model itself.
* ``multirotor`` (extra ``sim``): :class:`sitl_mock._multirotor.MultirotorPlant`, a rigid-body quadrotor
  behind a PX4-style cascade (``autopilot="px4"``) or a plainer PID style (``autopilot="pid"``).
* ``MODULE:NAME``: the factory ``NAME`` of the importable ``MODULE`` (:func:`load_plant_factory`), called
  with a :class:`sitl_mock.PlantContext`; or, in process, a plant object or a factory given to
  ``MockVehicle(config, plant=...)`` (:func:`plant_from`). Either way the result must implement
  :class:`sitl_mock.Plant` (:func:`sitl_mock._plant.check_plant`).

Both built-in plants take the scheduled changes of ``options.changes`` (``--change``,
:mod:`sitl_mock._changes`); a plant of your own takes none.
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np

from rrlqr.validation import MissingExtraError
from rrlqr.vehicles import VehicleModel

from ._alpha import AlphaSource
from ._changes import describe_times
from ._limits import Limits
from ._linear import LinearPlant
from ._plant import Plant, PlantContext, PlantFactory, check_plant
from ._plant_options import PlantOptions

__all__ = ["MissingExtraError", "describe_plant", "load_plant_factory", "make_plant", "plant_from"]

_SIM_HINT = "install the 'sim' extra (pip install 'rrlqr[sim]')"


def load_plant_factory(spec: str) -> PlantFactory:
    """The factory ``NAME`` of ``MODULE`` for a ``MODULE:NAME`` reference (the module is imported).

    Raises
    ------
    ValueError
        The module cannot be imported, has no such name, or the name is not callable.
    """
    module_name, _, attr = spec.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"plant {spec}: cannot import {module_name}: {exc}") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ValueError(f"plant {spec}: {module_name} has no {attr}") from None
    if not callable(obj):
        raise ValueError(f"plant {spec}: {attr} is not a plant factory (it is not callable)")
    return obj


def plant_from(plant: Plant | PlantFactory, context: PlantContext, *, source: str = "the plant") -> Plant:
    """``plant`` itself (an object implementing :class:`sitl_mock.Plant`) or what a factory makes of
    ``context``; checked against the protocol.

    A class is a factory (it is called with ``context``); an object with a ``step`` method is a plant.

    Raises
    ------
    ValueError
        The object (or what the factory returned) does not implement the protocol.
    """
    if isinstance(plant, type) or not hasattr(plant, "step"):
        if not callable(plant):
            raise ValueError(f"{source} must be a sitl_mock.Plant or a factory of one, got "
                             f"{type(plant).__name__}")
        plant = plant(context)
    return check_plant(plant, source)


def make_plant(options: PlantOptions, vehicle: VehicleModel, alpha: AlphaSource, *, limits: Limits,
               process_noise: np.ndarray, rng: np.random.Generator, wind_rng: np.random.Generator) -> Plant:
    """The plant ``options`` ask for, stepped at ``vehicle.dt``.

    Parameters
    ----------
    options : PlantOptions
    vehicle : VehicleModel
        The linear plant's model; for the multirotor its ``dt`` is the control period.
    alpha : AlphaSource
    limits : Limits
    process_noise : (8,) ndarray
        Linear plant only (the multirotor has wind instead; a plant of your own gets it in its context):
        per-state standard deviation per step.
    rng, wind_rng : numpy.random.Generator
        Generators of the process noise and of the turbulence (a plant of your own gets ``wind_rng`` as
        :attr:`sitl_mock.PlantContext.rng`).

    Raises
    ------
    MissingExtraError
        ``multirotor`` without rotorpy installed.
    ValueError
        A bad airframe, process noise asked of the multirotor, or a factory that cannot be loaded or
        makes no plant.
    """
    if options.kind == "linear":
        return LinearPlant(vehicle, alpha, limits=limits, process_noise=process_noise, rng=rng,
                           changes=options.changes)
    if options.factory is not None:
        context = PlantContext(float(vehicle.dt), limits, vehicle, alpha, wind_rng,
                               np.asarray(process_noise, dtype=float))
        return plant_from(load_plant_factory(options.factory), context, source=f"plant {options.factory}")
    if np.any(np.asarray(process_noise) > 0):
        raise ValueError("process noise applies to the linear plant; the multirotor has wind (--wind)")
    try:
        from ._multirotor import MultirotorPlant, load_airframe
    except ImportError:
        raise MissingExtraError(f"the multirotor plant needs rotorpy: {_SIM_HINT}") from None
    airframe = load_airframe(options.airframe, mass_scale=options.mass_scale, drag_scale=options.drag_scale,
                             motor_tau_scale=options.motor_tau_scale, thrust_scale=options.thrust_scale)
    return MultirotorPlant(airframe, dt=vehicle.dt, limits=limits, wind=options.wind, rng=wind_rng,
                           attitude_substeps=options.attitude_substeps, autopilot=options.autopilot,
                           changes=options.changes)


def describe_plant(plant: Plant, options: PlantOptions | None, vehicle: VehicleModel) -> str:
    """What flies, for the mock's start line: the model, the multirotor's airframe, or the plant's kind,
    and when the scheduled changes come (``--change``).

    ``options`` None: a plant given as an object or a factory in process.
    """
    changes = describe_times(options.changes) if options is not None else ""
    tail = f", {changes}" if changes else ""
    if options is not None and options.kind == "linear":
        return f"{vehicle.name} model{tail}"
    if options is not None and options.kind == "multirotor":
        return f"multirotor {options.airframe}, wind {options.wind}, {options.autopilot} autopilot{tail}"
    where = f" from {options.factory}" if options is not None and options.factory else ""
    return f"{plant.kind} plant{where}"
