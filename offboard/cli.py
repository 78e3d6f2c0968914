"""``offboard fly``: take off, fly the figure-8 with the robust regulator's gains, land.

Without ``--url`` the mock vehicle (:mod:`sitl_mock`) is started in this process and flown over loopback UDP;
with ``--url`` no module of the mock is loaded. This module parses the command line and calls the flight
(:mod:`offboard.flight`) and the steps the flying commands share (:mod:`offboard._cli_common`);
``offboard excite`` and ``offboard identify`` are :mod:`offboard.identify.cli`'s, ``offboard campaign``
:mod:`offboard.campaign.cli`'s.

Before anything is sent, the gain must be Schur stable over the model's polytope and reach the margins of
:data:`rrlqr.DEFAULT_REQUIREMENTS` (``--gain-margin``, ``--delay-margin``; :func:`offboard.check_gain`), else
the flight is refused (exit 2); ``--allow-unsafe-gain`` lets it through for fault testing, and says so.

Exit codes (:data:`EXIT_CODES`, also in ``--help``): 0 the whole trajectory was flown and the vehicle
confirmed it landed and disarmed; 1 flight aborted (a tracking check, stale telemetry, a failsafe, a vehicle
that did not confirm landing; the line says the cause and what the vehicle confirmed afterwards); 2 bad input
or an unsafe gain; 3 a command was refused or not confirmed (arming or offboard denied); 4 no link to the
vehicle, or the link went silent and never came back (the line gives the last known state); 5 handed over to
a pilot: the vehicle switched to a pilot's mode (POSCTL, ALTCTL, MANUAL, ...) after flying in ours, so
setpoints stopped at once and no command followed (the line gives its mode, landed state, armed state and
height as it reports them; it may still be flying, under the pilot); 130 interrupted by Ctrl-C (SIGINT), 143
terminated by SIGTERM (128 + the signal number, the shell's convention), after hold, land, disarm were tried.

The summaries (the pre-flight one over ``--url``, and the one at the end) say which setpoint axes the gain
flies and which are held by position hold, and by what law (``control``); the position error's maximum is
taken after the entry transient (:data:`offboard.flight.ENTRY_RULE`), whose largest error is given apart.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import logging
import os
import signal
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from mavwire import add_plant_arguments
from rrlqr import (
    GainFile,
    MarginRequirements,
    Weights,
    check_gain_for_model,
    design,
    load_gain,
    tuning_requirements,
)
from rrlqr.cli import OneLineParser
from rrlqr.online import OnlineDesigner, OnlineSettings
from rrlqr.validation import MissingExtraError, as_matrix, as_positive_scalar
from rrlqr.vehicles import VEHICLES, VehicleModel
from trajectories import Figure8, Hover

from ._cli_common import (
    EXIT_CODES,
    FAST_HELP,
    TRANSPORT_HELP,
    URL_HELP,
    Progress,
    add_gain_check_arguments,
    add_supervision_arguments,
    check_lockstep,
    fly_then,
    gain_check,
    load_vehicle,
    load_vehicle_and_notes,
    print_summary,
    show_preflight,
    start_embedded_mock,
    summary_extras,
    supervision,
    warn_link,
)
from .campaign.cli import add_parser as add_campaign_parser
from .flight import (
    AbortLimits,
    Flight,
    FlightAborted,
    FlightConfig,
    FlightSummary,
    GainCheck,
    PilotHandover,
    SetpointLimits,
    TrackingController,
    describe_control,
    plot_flight,
)
from .flight._online import EXECUTORS, OnlineTrackingController
from .identify.cli import add_subcommands as add_identify_subcommands
from .transports import CommandError, LinkError, open_transport, parse_url

__all__ = ["EXIT_CODES", "build_parser", "describe_control", "load_vehicle", "main"]


class _FlownGain(NamedTuple):
    """The gain to fly, where it comes from, and the design it came from (``None``: not recorded)."""

    K: np.ndarray
    note: str
    weights: Weights | None
    mu: float | None
    form: str | None
    beta: float | None


def _gain(args: argparse.Namespace, vehicle: VehicleModel) -> _FlownGain:
    """The gain (designed at start-up, or ``--gain``'s file, read once) and the design it came from."""
    if args.gain is None:
        r = design(vehicle.model, vehicle.weights, form=vehicle.form, mu=vehicle.mu, beta=vehicle.beta,
                   method="doubling")
        note = f"designed at start-up ({vehicle.form} form, mu {vehicle.mu:g})"
        return _FlownGain(r.K, note, vehicle.weights, vehicle.mu, vehicle.form, vehicle.beta)
    g = load_gain(args.gain)
    check_gain_for_model(g, vehicle.model, source=f"--gain {args.gain}")
    weights = _gain_file_weights(g, args.gain, vehicle)
    return _FlownGain(g.K, f"from {args.gain}", weights, g.mu, g.form, g.beta)


def _gain_file_weights(g: GainFile, path: Path, vehicle: VehicleModel) -> Weights | None:
    """The weights a gain file says it was designed with (:attr:`rrlqr.GainFile.Q` and ``R``), checked
    against the model's sizes, or ``None`` when it does not say."""
    if g.Q is None or g.R is None:
        return None
    n, m = vehicle.model.n, vehicle.model.m
    try:
        return Weights(as_matrix("Q", g.Q, shape=(n, n)), as_matrix("R", g.R, shape=(m, m)), np.eye(n))
    except ValueError as exc:
        raise ValueError(f"--gain {path}: {exc}") from None


def _online_vehicle(args: argparse.Namespace, vehicle: VehicleModel, gain: _FlownGain) -> VehicleModel:
    """The model ``--online`` re-designs with: the gain's own design settings (the model's, or those a
    ``--gain`` file records; ``ValueError``, exit 2, when the file does not say them)."""
    if args.gain is None:
        return vehicle
    if gain.weights is None or gain.mu is None or gain.form not in ("closed", "block"):
        raise ValueError(f"--online with --gain {args.gain}: the file does not record the design it came "
                         "from (form, mu, Q and R, as 'rrlqr design --format json' and 'rrlqr tune --output' "
                         "write them), so the gain cannot be re-designed the same way; leave --gain out to "
                         "start from the model's own design")
    return dataclasses.replace(vehicle, weights=gain.weights, mu=float(gain.mu), form=gain.form,
                               beta=gain.beta)


def _online_designer(args: argparse.Namespace, vehicle: VehicleModel) -> OnlineDesigner:
    """The re-design of ``--online`` with the command line's settings (``ValueError``, exit 2, naming the
    option, for a bad one or a model it cannot follow). Every re-designed gain keeps ``--gain-margin`` and
    ``--delay-margin`` (the floor) and what a tuned gain keeps (:func:`rrlqr.tuning_requirements`: gain
    margin 2, 0.15 s of extra delay), or at least what the gain flying keeps when that is less
    (:class:`rrlqr.online.OnlineDesigner`)."""
    try:
        settings = OnlineSettings(forgetting=args.forgetting, redesign_every_s=args.redesign_every_s,
                                  min_excitation=args.min_excitation)
    except ValueError as exc:
        text = str(exc)
        for field_name, option in (("redesign_every_s", "--redesign-every"), ("forgetting", "--forgetting"),
                                   ("min_excitation", "--min-excitation")):
            text = text.replace(field_name, option)
        raise ValueError(text) from None
    tuned = tuning_requirements(vehicle.dt)
    floor = MarginRequirements(args.gain_margin, args.delay_margin, tuned.sensitivity_peak)
    target = MarginRequirements(max(args.gain_margin, tuned.gain_margin),
                                max(args.delay_margin, tuned.delay_margin_steps), tuned.sensitivity_peak)
    return OnlineDesigner(vehicle, requirements=floor, target=target, settings=settings)


def _online_executor(args: argparse.Namespace) -> str:
    """``--online-executor``, ``auto`` resolved: inline for a lockstep vehicle, else a process."""
    if args.online_executor != "auto":
        return str(args.online_executor)
    return "inline" if args.fast else "process"


def _trajectory(args: argparse.Namespace) -> Any:
    if args.trajectory == "hover":
        return Hover(position_m=(0.0, 0.0, -args.altitude), duration_s=args.period * args.laps)
    return Figure8(period_s=args.period, amplitude_x_m=args.size_x, amplitude_y_m=args.size_y,
                   altitude_m=args.altitude, laps=args.laps)


def _check_plot_target(path: Path) -> None:
    """Before the flight: the plot extra is installed and ``path`` can be written (else exit 4 or 2)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise MissingPlotExtra("--plot needs matplotlib: install the 'plot' extra "
                               "(pip install 'rrlqr[plot]')") from None
    parent = path.resolve().parent
    if path.is_dir() or (parent.is_dir() and not os.access(parent, os.W_OK)) or (
            path.exists() and not os.access(path, os.W_OK)):
        raise ValueError(f"cannot write --plot {path}: not a writable file")
    if not parent.is_dir():
        raise ValueError(f"cannot write --plot {path}: directory {parent} does not exist")
    if path.suffix.lower() != ".png":
        raise ValueError(f"--plot {path}: the picture is a PNG file, name it *.png")


class MissingPlotExtra(RuntimeError):
    """``--plot`` without matplotlib (exit code 4)."""


async def _fly(args: argparse.Namespace) -> int:
    if args.plot is not None:
        _check_plot_target(args.plot)
    vehicle, model_note, covers = load_vehicle_and_notes(args.model, args.rate)
    gain = _gain(args, vehicle)
    K, gain_note, weights, mu = gain.K, gain.note, gain.weights, gain.mu
    designer = (_online_designer(args, _online_vehicle(args, vehicle, gain)) if args.online
                else None)  # bad input before the gain check
    traj = _trajectory(args)
    fence, divergence = supervision(args)
    size = f"--size-x {args.size_x:g}, --size-y {args.size_y:g}, " if args.trajectory == "figure8" else ""
    fence.check_trajectory(traj, f"the {args.trajectory} trajectory ({size}--altitude {args.altitude:g})")
    limits = SetpointLimits(args.max_speed, args.max_vertical_speed, args.max_yaw_rate)
    controller = (TrackingController(vehicle, K, traj, limits=limits) if designer is None else
                  OnlineTrackingController(vehicle, K, traj, designer=designer, limits=limits,
                                           executor=_online_executor(args)))
    controller.check_limits()
    control = describe_control(controller)
    notes = [model_note] if model_note is not None and args.gain is None else []
    check = gain_check(args, vehicle, K, what=f"the gain {gain_note}", weights=weights, mu=mu, covers=covers,
                       notes=notes)
    gain_note = "; ".join([gain_note, *notes])
    abort = AbortLimits(min_altitude_m=args.min_altitude, abort_error_m=args.abort_error,
                        saturation_timeout_s=args.saturation_timeout, **divergence)
    config = FlightConfig(rate_hz=args.rate, stale_after_s=args.stale_after,
                          connect_timeout_s=args.connect_timeout, recovery_timeout_s=args.recovery_timeout,
                          abort=abort, geofence=fence, lockstep=args.fast)
    warn_link(args, config)
    log_path = args.log
    tmp = None
    if args.plot is not None and log_path is None:
        tmp = tempfile.NamedTemporaryFile(suffix=".csv", delete=False)  # noqa: SIM115 - removed below
        tmp.close()
        log_path = Path(tmp.name)
    progress = Progress(args.laps, args.period, not args.quiet)
    extra: dict[str, Any] = {"model": vehicle.name, "gain": gain_note, "transport": args.transport,
                             "trajectory": f"{args.trajectory}, {traj.duration_s:.2f} s, peak speed "
                             f"{traj.peak_speed_m_s:.2f} m/s"}
    async with contextlib.AsyncExitStack() as stack:
        url = args.url
        if url is None:
            url, extra["vehicle"] = await start_embedded_mock(stack, args, vehicle, limits)
        else:
            if args.fast:
                extra["vehicle"] = f"at {url}, in lockstep as --fast says"
            _preflight(args, vehicle, gain_note, traj, limits, abort, check, control)
        if isinstance(controller, OnlineTrackingController):
            stack.callback(controller.close)
            controller.start()  # the design process is up before anything is sent
            st = controller.settings
            extra["online"] = (f"executor {controller.executor}; forgetting {st.forgetting:g}, "
                               f"re-design every {st.redesign_every_s:g} s")
        flight = Flight(open_transport(args.transport, url), controller, config, log_path=log_path,
                        progress=progress)
        args.summary = flight.summary
        plot_error: str | None = None

        def finish(refused: bool) -> None:
            nonlocal plot_error
            summary_extras(args, flight, extra)
            if isinstance(controller, OnlineTrackingController):
                extra["online"] = controller.record() if args.json else controller.describe()
            if not refused and args.plot is not None and log_path is not None and Path(log_path).exists():
                try:
                    plot_flight(log_path, args.plot, title=f"{vehicle.name}: {args.trajectory}")
                    extra["plot"] = f"written to {Path(args.plot).resolve()}"
                except (OSError, ValueError) as exc:
                    plot_error = f"cannot write --plot {args.plot}: {getattr(exc, 'strerror', None) or exc}"
            if not refused:
                print_summary(flight.summary, as_json=args.json, extra=extra, K=K, vehicle=vehicle,
                              check=check, control=control)
            if tmp is not None:
                Path(tmp.name).unlink(missing_ok=True)

        await fly_then(flight, progress, finish)
    if plot_error is not None:
        raise ValueError(plot_error)
    return 0 if flight.summary.completed else 1


def _preflight(args: argparse.Namespace, vehicle: VehicleModel, gain_note: str, traj: Any,
               limits: SetpointLimits, abort: AbortLimits, check: GainCheck, control: dict[str, Any]) -> None:
    """Print what is about to fly, before anything is sent to a vehicle that is not the embedded mock.

    Parameters
    ----------
    args : argparse.Namespace
        The ``fly`` options.
    vehicle : VehicleModel
    gain_note : str
        Where the gain comes from.
    traj : Trajectory
    limits : SetpointLimits
    abort : AbortLimits
    check : GainCheck
        The gain's margins and safety check.
    control : dict
        Which axes the gain flies and which are held (:func:`describe_control`).
    """
    t = np.linspace(0.0, float(traj.duration_s), 2001)
    p = traj.sample(t).position_m
    head = [f"gain: {gain_note}", f"control: {control['text']}"]
    show_preflight(args, vehicle, head, check, limits, abort, [
        f"trajectory: {args.trajectory}, {float(traj.duration_s):.2f} s, peak speed "
        f"{traj.peak_speed_m_s:.2f} m/s; north {p[:, 0].min():+.2f} to {p[:, 0].max():+.2f} m, east "
        f"{p[:, 1].min():+.2f} to {p[:, 1].max():+.2f} m, height {-p[:, 2].max():.2f} to "
        f"{-p[:, 2].min():.2f} m, relative to the position after take-off"])


def build_parser() -> argparse.ArgumentParser:
    """The ``offboard`` argument parser."""
    parser = OneLineParser(prog="offboard", description="Fly a trajectory offboard on a PX4-style autopilot "
                           "with the robust recursive regulator's gains.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser, metavar="COMMAND")
    f = sub.add_parser("fly", help="take off, fly the trajectory, land",
                       description="Take off, fly the trajectory with velocity setpoints u = u_ff + K x, "
                       "hold, land, disarm. Without --url an embedded mock vehicle is flown over loopback "
                       "UDP.", epilog=EXIT_CODES)
    f.add_argument("--url", help=URL_HELP)
    f.add_argument("--transport", choices=("pymavlink", "mavsdk"), default="pymavlink", help=TRANSPORT_HELP)
    f.add_argument("--model", default="px4", metavar="NAME|FILE",
                   help=f"vehicle model: {', '.join(VEHICLES)} or a model file (default px4)")
    f.add_argument("--gain", type=Path, metavar="FILE", help="gain file from 'rrlqr design --format json' "
                   "(default: design at start-up)")
    f.add_argument("--trajectory", choices=("figure8", "hover"), default="figure8",
                   help="figure-8 (Gerono lemniscate) or hover at the take-off point")
    f.add_argument("--laps", type=int, default=1, metavar="N", help="number of laps (or hover periods)")
    f.add_argument("--period", type=float, default=12.0, metavar="S", help="duration of one lap, s")
    f.add_argument("--size-x", type=float, default=2.0, metavar="M",
                   help="figure-8 half-width along north, m")
    f.add_argument("--size-y", type=float, default=1.0, metavar="M",
                   help="figure-8 half-width along east, m")
    f.add_argument("--altitude", type=float, default=2.0, metavar="M",
                   help="flight altitude above the take-off point, m")
    f.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="control and telemetry rate, Hz")
    f.add_argument("--fast", action="store_true", help=FAST_HELP)
    f.add_argument("--alpha", default="random",
                   help="embedded mock's uncertainty: random | fixed:a1,...,aV (simplex weights)")
    f.add_argument("--seed", type=int, default=0, metavar="N",
                   help="embedded mock's random seed (integer >= 0)")
    f.add_argument("--stale-after", type=float, default=0.2, metavar="S",
                   help="telemetry age that stops tracking, s")
    f.add_argument("--connect-timeout", type=float, default=15.0, metavar="S", help="wait for the vehicle, s")
    f.add_argument("--min-altitude", type=float, default=0.5, metavar="M",
                   help="abort below this height above the take-off point while tracking, m")
    f.add_argument("--abort-error", type=float, default=1.0, metavar="M",
                   help="abort when the position error exceeds this, m")
    f.add_argument("--saturation-timeout", type=float, default=1.0, metavar="S",
                   help="abort when setpoints stay saturated this long, s")
    f.add_argument("--recovery-timeout", type=float, default=60.0, metavar="S",
                   help="after an abort or an outage, keep trying hold, land, disarm this long, s")
    f.add_argument("--max-speed", type=float, default=5.0, metavar="M_S",
                   help="horizontal setpoint limit, m/s")
    f.add_argument("--max-vertical-speed", type=float, default=2.0, metavar="M_S",
                   help="vertical setpoint limit, m/s")
    f.add_argument("--max-yaw-rate", type=float, default=1.5, metavar="RAD_S",
                   help="yaw-rate setpoint limit, rad/s")
    add_supervision_arguments(f)
    add_gain_check_arguments(f)
    o = f.add_argument_group("online regulation (--online)")
    o.add_argument("--online", action="store_true",
                   help="identify the velocity loops while flying (recursive least squares from the model's "
                   "coefficients) and re-design the gain on the current polytope; a new gain is blended in, "
                   "in steps, only when every step keeps on that polytope --gain-margin, --delay-margin and "
                   "the margins of a tuned gain (gain margin 2, 0.15 s of extra delay), or at least those of "
                   "the gain flying when it has less; else the last one stays. Needs a model with setpoints "
                   "in m/s")
    o.add_argument("--online-executor", choices=("auto", *EXECUTORS), default="auto",
                   help="where re-designs run: process (a separate process, off the control path), inline "
                   "(in the loop: reproducible, for lockstep vehicles); default auto: inline with --fast, "
                   "else process")
    d = OnlineSettings()
    o.add_argument("--forgetting", type=float, default=d.forgetting, metavar="LAMBDA",
                   help="forgetting factor per period (dimensionless), in (0, 1] (default "
                   f"{d.forgetting:g}: a memory of 1/(1 - LAMBDA) periods)")
    o.add_argument("--redesign-every", dest="redesign_every_s", type=float, default=d.redesign_every_s,
                   metavar="S",
                   help=f"time between re-designs while tracking, s (default {d.redesign_every_s:g})")
    o.add_argument("--min-excitation", type=float, default=d.min_excitation, metavar="M_S",
                   help="an axis learns only while its setpoint's standard deviation over the last "
                   f"{d.excitation_window_s:g} s is at least this, m/s (default {d.min_excitation:g})")
    f.add_argument("--log", type=Path, metavar="FILE.csv", help="flight log, one row per control period")
    f.add_argument("--plot", type=Path, metavar="FILE.png",
                   help="flight picture: path, altitude, per-axis errors and velocities, phases (PNG)")
    f.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    f.add_argument("--quiet", action="store_true", help="no live progress line")
    f.add_argument("--verbose", action="store_true", help="log everything (vehicle messages, debug)")
    add_campaign_parser(sub)
    add_plant_arguments(f)  # the embedded mock's plant
    f.set_defaults(run=_fly)
    add_identify_subcommands(sub)  # offboard excite, offboard identify
    return parser


def _check(args: argparse.Namespace) -> None:
    for name in ("laps",):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name} must be >= 1")
    for name in ("period", "size_x", "size_y", "altitude", "rate", "stale_after", "connect_timeout",
                 "min_altitude", "abort_error", "saturation_timeout", "recovery_timeout",
                 "max_speed", "max_vertical_speed", "max_yaw_rate"):
        as_positive_scalar(f"--{name.replace('_', '-')}", getattr(args, name))
    if args.seed < 0:
        raise ValueError(f"--seed must be an integer >= 0, got {args.seed}")
    if args.url is not None:
        try:  # a bad URL is bad input, before anything is printed or opened
            parse_url(args.url)
        except ValueError as exc:
            raise ValueError(f"bad --url: {exc}") from None
    if args.rate > 250:
        raise ValueError("--rate must be at most 250 Hz")
    check_lockstep(args)
    if args.min_altitude >= args.altitude:
        raise ValueError(f"--min-altitude ({args.min_altitude:g} m) must be below --altitude "
                         f"({args.altitude:g} m)")


#: How a failure ends the command: exception type, the word on stderr, the exit code (first match wins).
_FAILURES: tuple[tuple[type[BaseException], str, int], ...] = (
    (ValueError, "error", 2),
    (MissingPlotExtra, "error", 4),
    (CommandError, "command failed", 3),
    (LinkError, "no link", 4),
    (PilotHandover, "handed over to the pilot", 5),
    (FlightAborted, "flight aborted", 1),
    (OSError, "cannot open the link", 4),
    (MissingExtraError, "error", 4),
    (ImportError, "missing extra", 4),
)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``offboard`` console script; returns the exit code."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        if getattr(args, "run_sync", None) is not None:  # a subcommand that runs its own loops (campaign)
            return args.run_sync(args)
        if args.command == "fly":
            _check(args)
        return asyncio.run(_main(args))
    except tuple(kind for kind, _, _ in _FAILURES) as exc:
        label, code = next((label, code) for kind, label, code in _FAILURES if isinstance(exc, kind))
        text = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        print(f"offboard: {label}: {text.splitlines()[0] if text else type(exc).__name__}", file=sys.stderr)
        return code
    except (KeyboardInterrupt, asyncio.CancelledError):
        sig: signal.Signals = getattr(args, "stop_signal", signal.SIGINT)
        summary: FlightSummary | None = getattr(args, "summary", None)
        if summary is None:
            outcome = "nothing was sent to the vehicle"
        elif summary.landed_confirmed:
            outcome = "vehicle confirmed landed and disarmed"
        else:
            outcome = (f"vehicle NOT confirmed landed: it reports {summary.final_mode}, "
                       f"{summary.final_landed_state}, {'armed' if summary.armed_at_end else 'disarmed'}")
        print(f"offboard: interrupted by {sig.name}: {outcome}", file=sys.stderr)
        return 128 + int(sig)


async def _main(args: argparse.Namespace) -> int:
    loop = asyncio.get_running_loop()
    task = asyncio.current_task()
    assert task is not None

    def stop(sig: signal.Signals) -> None:
        args.stop_signal = sig  # the exit code says which: 128 + its number
        for s in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(s)  # a second signal kills the process the usual way
        task.cancel()

    for s in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(s, stop, s)
    try:
        return int(await args.run(args))
    except asyncio.CancelledError:
        raise KeyboardInterrupt from None


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
