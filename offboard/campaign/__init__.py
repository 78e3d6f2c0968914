"""A flight campaign: one trajectory, a family of vehicles, several controllers, statistics.

Owns ``offboard campaign`` (its command line: :mod:`offboard.campaign.cli`), in one module per piece: the
family (:mod:`~offboard.campaign._family`), the controllers and their gains
(:mod:`~offboard.campaign._designs`), the vehicles and flight specs (:mod:`~offboard.campaign._specs`), one
flight (:mod:`~offboard.campaign._flights`) on a simulated clock and link (:mod:`~offboard.campaign._simnet`),
the executors (:mod:`~offboard.campaign._executors`), the statistics (:mod:`~offboard.campaign._statistics`),
the outputs (:mod:`~offboard.campaign._output`) and the whole campaign (:func:`run_campaign`).

The question it answers: over all the vehicles I will fly, does the robust gain track better and more safely
than what I would use otherwise? The pieces:

* **The family** (:class:`Family`): how the vehicles differ. On the ``linear`` plant (the mock flying the
  uncertain model itself, where the true polytope is known: the control experiment) a vehicle is an alpha
  sequence: frozen at a point of the simplex, or switching between points at random times, plus velocity
  process noise. Vehicle ``i`` of a campaign with seed ``s`` is drawn from ``SeedSequence([s, i])`` alone, so
  a larger campaign contains the smaller one.
* **The controllers** (:data:`CONTROLLERS`): ``rrlqr-closed`` and ``rrlqr-block`` (the robust regulator's two
  forms), ``lqr`` (the nominal model's LQR), ``lmi`` (the extended LMI of de Oliveira, Bernussou and Geromel
  on the same polytope), all four as velocity setpoints ``u = u_ff + K x``; ``px4`` (position, velocity and
  acceleration setpoints: the autopilot's position loop tracks; on the linear plant that loop is the mock's
  position P loop, ``v = v_ff + 1.0 (p_ref - p)``, documented in :mod:`sitl_mock._vehicle`); ``feedforward``
  (the reference velocity, no feedback); ``rrlqr-online`` (opt-in, not in :data:`DEFAULT_CONTROLLERS`:
  ``rrlqr-closed``'s gain and knobs to start from, identified and re-designed in flight, inline). Gains are
  designed once, before the flights, and travel inside the flight specs.
* **A flight** (:func:`run_flight`) is a pure task: a :class:`FlightSpec` in (vehicle, controller, gain,
  trajectory, seeds), a :class:`FlightRecord` out. It runs the same :class:`~offboard.Flight`,
  :class:`~offboard.PymavlinkTransport` and :class:`sitl_mock.MockVehicle` code as ``offboard fly --fast``,
  on a :class:`~offboard.campaign._simnet.SimulatedLoop` (simulated clock, in-memory loopback UDP carrying
  the real MAVLink bytes), so the same spec gives the same record, bit for bit, in any process: which
  executor runs it does not matter. ``link="udp"`` flies the same spec over real loopback UDP in lockstep
  instead (the check that the simulated link changes nothing that matters).
* **Executors**: a local process pool (:func:`run_local`) or a Dask cluster (:func:`run_dask`).
* **Statistics** (:func:`summarize`): per controller, the median, 95th percentile and worst case of each
  metric over the scored flights, the outcomes, and the checks the campaign is meant to answer.
* **Output**: the text table (:func:`to_text`), one JSON object (:func:`to_json`), a CSV of every flight
  (:func:`write_csv`), the plots (:func:`plot_campaign`).

Per flight, over the tracking phase (from OFFBOARD to the end of the trajectory and its hold): RMS 3-D
position error (m), its maximum after the entry transient and its maximum in it apart (m; the rule of
:data:`offboard.flight.ENTRY_RULE`, :func:`offboard.flight.split_entry`, as in ``offboard fly``'s
summary and picture), RMS 3-D velocity error (m/s), setpoint effort (RMS of the norm of the
velocity setpoint sent, m/s; for ``px4`` the velocity feed-forward, the position loop's correction being
inside the vehicle), fraction of setpoints changed by the limits, the outcome (``completed``; ``aborted`` with
its cause, by the flight's supervisor or a refused command; ``crashed``: the vehicle touched the ground while
tracking or holding, or its physics diverged), and the wall time of the flight (s; the only field that
differs between two runs of one spec).
"""

from ._designs import CONTROLLERS, DEFAULT_CONTROLLERS, GAIN_CONTROLLERS, ONLINE, Gains, design_gains
from ._executors import default_workers, executor, run_dask, run_local
from ._family import Family, TrajectorySpec, load_family
from ._flights import (
    EXCITE_AXES,
    METRICS,
    ExciteRecord,
    FlightRecord,
    classify,
    identify_family,
    run_excite,
    run_flight,
)
from ._output import plot_campaign, to_json, to_text, worst_flights, write_csv
from ._run import run_campaign
from ._specs import (
    ExciteSpec,
    FlightSpec,
    LinearVehicle,
    MultirotorVehicle,
    family_vehicle,
    make_excite_specs,
    make_specs,
    sample_multirotor,
    sample_vehicle,
    split,
    vehicle_seed,
)
from ._statistics import HOPES, RATIO_TOLERANCE, CampaignResult, summarize

__all__ = ["CONTROLLERS", "DEFAULT_CONTROLLERS", "EXCITE_AXES", "GAIN_CONTROLLERS", "HOPES", "METRICS",
           "ONLINE", "RATIO_TOLERANCE", "CampaignResult", "ExciteRecord", "ExciteSpec", "Family",
           "FlightRecord", "FlightSpec", "Gains", "LinearVehicle", "MultirotorVehicle", "TrajectorySpec",
           "classify", "default_workers", "design_gains", "executor", "family_vehicle", "identify_family",
           "load_family", "make_excite_specs", "make_specs", "plot_campaign", "run_campaign", "run_dask",
           "run_excite", "run_flight", "run_local", "sample_multirotor", "sample_vehicle", "split",
           "summarize", "to_json", "to_text", "vehicle_seed", "worst_flights", "write_csv"]
