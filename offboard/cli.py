"""``offboard fly``: take off, fly the figure-8 with the robust regulator's gains, land.

Without ``--url`` the mock vehicle (:mod:`sitl_mock`) is started in this process and flown over loopback UDP.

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
taken after the entry transient (:data:`offboard._flight.ENTRY_RULE`), whose largest error is given apart.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import math
import os
import signal
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rrlqr import (
    DEFAULT_REQUIREMENTS,
    MarginRequirements,
    UnsafeGainError,
    Weights,
    check_gain_for_model,
    design,
    load_gain,
    load_model_file,
    read_mapping,
)
from rrlqr.cli import OneLineParser
from rrlqr.validation import MissingExtraError, as_matrix, as_positive_scalar
from rrlqr.vehicles import (
    AXES,
    DEFAULT_STATES,
    POSITION_OF,
    STATE_LABELS,
    VEHICLES,
    VehicleModel,
    get_vehicle,
    px4,
    vehicle_from_file,
)
from sitl_mock import add_plant_arguments
from trajectories import Figure8, Hover

from ._controller import SetpointLimits, TrackingController
from ._flight import ENTRY_RULE, Flight, FlightAborted, FlightConfig, FlightSummary, PilotHandover
from ._gaincheck import GainCheck, check_gain
from ._supervisor import DIVERGENCE_DEFAULT, AbortLimits, Geofence, divergence_limits
from ._transport import CommandError, LinkError, Transport, check_setpoint_clock, parse_url

__all__ = ["EXIT_CODES", "build_parser", "describe_control", "load_vehicle", "main"]

#: The exit codes of ``offboard fly`` and ``offboard excite`` in words (their ``--help`` shows it).
EXIT_CODES = ("exit codes: 0 flown, vehicle confirmed landed and disarmed; 1 aborted (the line: the cause, "
              "then what the vehicle confirmed); 2 bad input or an unsafe gain; 3 a command refused or not "
              "confirmed; 4 no link, or a link that never came back; 5 handed over to a pilot (the vehicle "
              "switched to a pilot's mode such as POSCTL or ALTCTL: setpoints stopped at once, no command "
              "sent; the line gives its mode, landed state, armed state and height as it reports them); 130 "
              "Ctrl-C, 143 SIGTERM")

#: The ``--url`` help of the commands that fly a vehicle (``offboard fly``, ``offboard excite``).
URL_HELP = ("udpin://0.0.0.0:14540 (listen, as for PX4 SITL), udpout://HOST:PORT, tcpout://HOST:PORT, "
            "tcpin://HOST:PORT, serial:///dev/DEVICE:BAUD (a telemetry radio or a companion computer's UART; "
            "BAUD in bit/s, default 57600, too slow for 100 Hz: use 921600 on a UART) or "
            "serial_flowcontrol:///dev/DEVICE:BAUD (the same with RTS/CTS); default: the embedded mock "
            "vehicle")
#: The ``--transport`` help of the commands that fly a vehicle.
TRANSPORT_HELP = "MAVLink library: pymavlink's codec on the shared link layer, or MAVSDK 4.x"
#: The ``--fast`` help of the commands that fly a vehicle.
FAST_HELP = ("lockstep: the embedded mock steps once per setpoint, as fast as the loop runs; with --url, "
             "says that the vehicle there does (sitl-mock --speed fast), which only the pymavlink transport "
             "flies")
#: Setpoints per second of the vehicle's clock above this many times the telemetry rate asked of it: the
#: vehicle's clock and the flight's disagree (one setpoint goes out per sample, or per missed period, so a
#: vehicle that keeps the rate gives the rate or less; lockstep under MAVSDK gave 1.3 to 6 times it).
SETPOINT_RATE_LIMIT = 1.25


def load_vehicle(spec: str, rate_hz: float) -> VehicleModel:
    """A built-in vehicle model (``px4`` at ``dt = 1/rate_hz``, ``quadrotor`` at 100 Hz) or a model file.

    A model file (:func:`rrlqr.vehicles.vehicle_from_file`) has the built-in layout of
    :data:`rrlqr.vehicles.STATE_LABELS` or names its states and inputs; setpoints in m/s;
    ``dt = 1 / rate_hz`` (s); design settings it leaves out take the defaults of
    :meth:`rrlqr.ModelFile.design_settings` (the same rule as ``rrlqr design``).

    Parameters
    ----------
    spec : str
        ``px4``, ``quadrotor`` or the path of a model file.
    rate_hz : float
        Control rate, Hz.
    """
    return _load_vehicle(spec, rate_hz)[0]


def _load_vehicle(spec: str, rate_hz: float) -> tuple[VehicleModel, str | None, str | None]:
    """:func:`load_vehicle`, the note on the defaults a model file left to the design (or ``None``) and
    what the file's polytope covers (:func:`_polytope_covers`, or ``None``)."""
    note = covers = None
    if spec == "px4":
        return px4(dt=1.0 / rate_hz), None, None
    looks_like_file = Path(spec).suffix.lower() in (".json", ".toml") or Path(spec).is_file()
    if spec in VEHICLES or not looks_like_file:
        vehicle = get_vehicle(spec)  # an unknown name says so, with the closest built-in
    else:
        data = read_mapping(spec)
        mf = load_model_file(spec)
        note = mf.design_settings()[3]
        vehicle = vehicle_from_file(spec, model_file=mf)
        covers = _polytope_covers(data)
    if not math.isclose(vehicle.dt * rate_hz, 1.0, rel_tol=1e-9):
        raise ValueError(f"model {vehicle.name!r} has dt = {vehicle.dt:g} s: "
                         f"fly it at --rate {1 / vehicle.dt:g}")
    return vehicle, note, covers


def _polytope_covers(data: dict[str, Any]) -> str | None:
    """What a model file's ``identification.polytope`` says it covers (``covers``, ``confidence``), if any."""
    ident = data.get("identification")
    poly = ident.get("polytope") if isinstance(ident, dict) else None
    if not isinstance(poly, dict):
        return None
    parts = []
    if isinstance(poly.get("covers"), str) and poly["covers"].strip():
        parts.append(poly["covers"].strip())
    conf = poly.get("confidence")
    if isinstance(conf, str) and conf.strip():
        parts.append(f"confidence {conf.strip()}")
    elif isinstance(conf, (int, float)) and not isinstance(conf, bool):
        parts.append(f"confidence {conf:g}")
    return "; ".join(parts) or None


def _gain(args: argparse.Namespace, vehicle: VehicleModel) -> tuple[np.ndarray, str, Weights | None,
                                                                     float | None]:
    """The gain, where it comes from, and the weights and ``mu`` it was designed with (``None``: unknown)."""
    if args.gain is None:
        r = design(vehicle.model, vehicle.weights, form=vehicle.form, mu=vehicle.mu, beta=vehicle.beta,
                   method="doubling")
        note = f"designed at start-up ({vehicle.form} form, mu {vehicle.mu:g})"
        return r.K, note, vehicle.weights, vehicle.mu
    g = load_gain(args.gain)
    check_gain_for_model(g, vehicle.model, source=f"--gain {args.gain}")
    return g.K, f"from {args.gain}", _gain_file_weights(args.gain, vehicle), g.mu


def _gain_file_weights(path: Path, vehicle: VehicleModel) -> Weights | None:
    """The weights a gain file says it was designed with (``Q`` and ``R``, at the top level or under
    ``weights``), or ``None`` when it does not say."""
    data = read_mapping(path)
    section = data.get("weights") if isinstance(data.get("weights"), dict) else data
    if "Q" not in section or "R" not in section:
        return None
    n, m = vehicle.model.n, vehicle.model.m
    try:
        return Weights(as_matrix("Q", section["Q"], shape=(n, n)), as_matrix("R", section["R"], shape=(m, m)),
                       np.eye(n))
    except ValueError as exc:
        raise ValueError(f"--gain {path}: {exc}") from None


def add_gain_check_arguments(parser: argparse.ArgumentParser) -> None:
    """``--gain-margin``, ``--delay-margin``, ``--allow-unsafe-gain`` (``offboard fly`` and ``excite``)."""
    d = DEFAULT_REQUIREMENTS
    parser.add_argument("--gain-margin", type=float, default=d.gain_margin, metavar="G",
                        help="refuse, before arming, a gain that is not Schur stable over the polytope for "
                        f"every input-gain factor in [1/G, G] (dimensionless, default {d.gain_margin:g})")
    parser.add_argument("--delay-margin", type=int, default=d.delay_margin_steps, metavar="N",
                        help="refuse, before arming, a gain that is not stable with N extra control periods "
                        f"of delay (integer number of periods, default {d.delay_margin_steps})")
    parser.add_argument("--allow-unsafe-gain", action="store_true",
                        help="FAULT TESTING ONLY: fly a gain that fails these checks, an unstable one "
                        "included (said on stderr and in the summary)")


def add_supervision_arguments(parser: argparse.ArgumentParser, *, divergence_note: str = "") -> None:
    """``--geofence`` and ``--divergence`` (``offboard fly`` and ``excite``); read them with
    :func:`supervision`. ``divergence_note`` is added to the divergence test's help."""
    d = Geofence()
    parser.add_argument("--geofence", default=f"{d.radius_m:g},{d.height_m:g}", metavar="RADIUS,HEIGHT",
                        help="cylinder around the take-off point that the vehicle must stay in: horizontal "
                        "radius and height, m. A plan reaching out of it is refused before arming (exit 2, "
                        "nothing sent); leaving it in flight ends the flight (hold, then land; exit 1)")
    parser.add_argument("--divergence", default=DIVERGENCE_DEFAULT, metavar="WINDOW_S,GROWTH|off",
                        help="the divergence test: abort when the position error rises at every check over "
                        "WINDOW_S seconds to GROWTH times its value without slowing (an unstable loop)"
                        f"{divergence_note}; off: no divergence test (--abort-error still applies)")


def supervision(args: argparse.Namespace) -> tuple[Geofence, dict[str, Any]]:
    """The geofence of ``--geofence`` and the :class:`offboard.AbortLimits` fields of ``--divergence``.

    Raises ``ValueError`` (exit 2, one line) naming the option on bad input.
    """
    return Geofence.parse(args.geofence), divergence_limits(args.divergence)


def gain_check(args: argparse.Namespace, vehicle: VehicleModel, K: Any, *, what: str, weights: Any = None,
               mu: float | None = None, covers: str | None = None, points: int = 201,
               notes: Sequence[str] = ()) -> GainCheck:
    """:func:`offboard.check_gain` with the command line's requirements; then ``notes`` and the warnings
    go to stderr (``offboard: note: ...``, ``offboard: warning: ...``).

    Raises :class:`rrlqr.UnsafeGainError` (exit 2, the one line on stderr) with the options that change the
    outcome. Call it before anything is opened or sent.
    """
    if not (math.isfinite(args.gain_margin) and args.gain_margin >= 1.0):
        raise ValueError(f"--gain-margin must be a factor >= 1, got {args.gain_margin:g}")
    if args.delay_margin < 0:
        raise ValueError(f"--delay-margin must be a whole number of periods >= 0, got {args.delay_margin}")
    req = MarginRequirements(args.gain_margin, args.delay_margin, DEFAULT_REQUIREMENTS.sensitivity_peak)
    try:
        check = check_gain(vehicle, K, requirements=req, weights=weights, mu=mu, what=what,
                           allow_unsafe=args.allow_unsafe_gain, covers=covers, points=points)
    except UnsafeGainError as exc:
        raise UnsafeGainError(f"{exc}; refused before arming (required margins: --gain-margin, "
                              "--delay-margin; --allow-unsafe-gain flies it anyway, for fault testing only)"
                              ) from None
    for line in notes:
        print(f"offboard: note: {line}", file=sys.stderr)
    for line in check.warnings:
        print(f"offboard: warning: {line}", file=sys.stderr)
    if check.overridden:
        print(f"offboard: warning: SAFETY CHECK OVERRIDDEN (--allow-unsafe-gain): {what} fails: "
              + "; ".join(check.failures), file=sys.stderr)
    return check


def _trajectory(args: argparse.Namespace) -> Any:
    if args.trajectory == "hover":
        return Hover(position_m=(0.0, 0.0, -args.altitude), duration_s=args.period * args.laps)
    return Figure8(period_s=args.period, amplitude_x_m=args.size_x, amplitude_y_m=args.size_y,
                   altitude_m=args.altitude, laps=args.laps)


def _transport(kind: str, url: str) -> Transport:
    if kind == "mavsdk":
        from ._mavsdk import MavsdkTransport, forward_native_log

        forward_native_log()  # the library's own lines go to logging: --verbose shows them, stderr stays ours
        return MavsdkTransport(url)
    from ._mavlink import PymavlinkTransport

    return PymavlinkTransport(url)


class _Progress:
    """Live line on stderr: lap, time on the trajectory, position error."""

    def __init__(self, laps: int, period_s: float, enabled: bool) -> None:
        self.laps, self.period_s, self.enabled = laps, period_s, enabled
        self.tty = sys.stderr.isatty()
        self._last_line = -math.inf

    def __call__(self, t: float, duration: float, err: float) -> None:
        if not self.enabled:
            return
        lap = min(self.laps, int(max(t, 0.0) // self.period_s) + 1)
        line = f"lap {lap}/{self.laps}  t {t:6.2f}/{duration:.2f} s  |e_p| {err:.3f} m"
        if self.tty:
            sys.stderr.write("\r" + line)
            sys.stderr.flush()
        elif t - self._last_line >= 5.0:
            self._last_line = t
            sys.stderr.write(line + "\n")

    def close(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")


def _gain_lines(K: np.ndarray, states: Sequence[str], inputs: Sequence[str]) -> list[str]:
    """The gain as text: one row per input (setpoint axis), one column per tracking-error state."""
    head = "  gain K (u = u_ff + K x; x = measured - reference, columns " + ", ".join(states) + "):"
    width = max(len(name) for name in inputs)
    rows = [f"    {name:>{width}s}: " + " ".join(f"{v + 0.0:9.4f}" for v in row)
            for name, row in zip(inputs, K, strict=True)]
    return [head, *rows]


def describe_control(controller: TrackingController) -> dict[str, Any]:
    """Which setpoint axes the gain flies and which are held, and by what law (the summaries' ``control``).

    Parameters
    ----------
    controller : TrackingController
        The axes of its model's layout are flown by the gain (``u = u_ff + K x``); the others are held on the
        reference by position hold, ``v_ref + k (p_ref - p)`` with ``k = controller.hold_gain_1_s`` (1/s).

    Returns
    -------
    dict
        ``gain_axes`` and ``held_axes`` (lists of ``north``, ``east``, ``down``, ``yaw``),
        ``hold_gain_1_s`` (1/s; ``None`` when no axis is held) and ``text``, the line the summaries print.
    """
    gain = [POSITION_OF[a] for a in controller.layout.axes]
    held = [POSITION_OF[a] for a in AXES if POSITION_OF[a] not in gain]
    k = float(controller.hold_gain_1_s)
    text = f"gain K on {', '.join(gain)} (u = u_ff + K x)"
    if held:
        text += (f"; {', '.join(held)} not in the model: held on the reference by position hold, not by the "
                 f"gain: v_ref + k (p_ref - p), k = {k:g} 1/s")
        if "yaw" in held:
            text += " (yaw: yaw_rate_ref + k (yaw_ref - yaw))"
    else:
        text += "; no axis held"
    return {"gain_axes": gain, "held_axes": held, "hold_gain_1_s": k if held else None, "text": text}


def written_log(flight: Flight, path: Path | None) -> str | None:
    """``"written to PATH (N rows)"`` when ``flight`` wrote its log to ``path`` (``--log``), else ``None``."""
    if path is None or flight.log_rows == 0:
        return None
    return f"written to {Path(path).resolve()} ({flight.log_rows} rows)"


def _print_summary(s: FlightSummary, *, as_json: bool, extra: dict[str, Any], K: np.ndarray | None = None,
                   vehicle: VehicleModel | None = None, check: GainCheck | None = None,
                   control: dict[str, Any] | None = None) -> None:
    """The summary of what happened: parts of the flight that never took place are left out.

    With ``K`` (and the ``vehicle`` whose layout names its columns and rows) the gain flown is shown too;
    with ``check`` its margins, its polytope and whether the safety check passed or was overridden (in JSON:
    ``margins``, an object, and ``safety_check``); with ``control`` (:func:`describe_control`) which axes
    the gain flies and which are held (in JSON: ``control``, that object). The maximum position error is
    the one after the entry transient (``max_position_error_m``); the entry's own is given apart
    (``entry_position_error_m``, over ``entry_transient_s``; :data:`offboard._flight.ENTRY_RULE`).
    """
    builtin = vehicle is None or tuple(vehicle.layout.states) == DEFAULT_STATES
    states: Sequence[str] = STATE_LABELS if builtin else vehicle.layout.states  # with units when built in
    inputs: Sequence[str] = ("north m/s", "east m/s", "down m/s", "yaw rad/s") if builtin \
        else vehicle.layout.inputs
    if as_json:
        gain = {} if K is None else {"K": np.asarray(K, dtype=float).tolist(), "K_states": list(states),
                                     "K_inputs": list(inputs)}
        if check is not None:
            gain.update(margins=check.as_dict(), safety_check=check.safety_text())
        if control is not None:
            gain["control"] = control
        sys.stdout.write(json.dumps({**extra, **gain, **s.as_dict()}) + "\n")
        return
    reached = s.setpoints_sent > 0 or s.final_mode not in ("", "UNKNOWN")
    if not reached and not s.completed:
        return  # the vehicle was never reached: the one-line error says it all
    head = f"flight {'completed' if s.completed else 'NOT completed'}"
    lines = [f"{head}: {s.reason}" if s.reason else head]
    if s.tracking_s > 0 and math.isfinite(s.rms_position_error_m):
        after = (f"max {s.max_position_error_m:.4f} m after the entry transient"
                 if math.isfinite(s.max_position_error_m) else "tracking ended within the entry transient")
        lines.append(f"  position error: RMS {s.rms_position_error_m:.4f} m over {s.tracking_s:.2f} s of "
                     f"tracking, {after}")
        lines.append(f"  entry transient: max {s.entry_position_error_m:.4f} m over its "
                     f"{s.entry_transient_s:.2f} s ({ENTRY_RULE})")
    else:
        lines.append("  no tracking: the trajectory was not started")
    if s.setpoints_sent > 0:
        rate = f"{s.setpoint_rate_hz:.1f} Hz while tracking, " if s.tracking_s > 0 else ""
        lines.append(f"  setpoints: {s.setpoints_sent} sent, {rate}{s.missed_periods} missed periods, "
                     f"{s.saturated} limited")
    if s.telemetry_duplicates or s.telemetry_reordered:
        lines.append(f"  telemetry: {s.telemetry_duplicates} duplicate and {s.telemetry_reordered} reordered "
                     "samples dropped (by the vehicle's time_boot_ms)")
    lat = s.latency_ms
    if lat:
        lines.append(f"  receive-to-send latency: p50 {lat['p50']:.3f} ms, p90 {lat['p90']:.3f} ms, "
                     f"p99 {lat['p99']:.3f} ms, max {lat['max']:.3f} ms")
    if s.final_mode not in ("", "UNKNOWN"):
        lines.append(f"  vehicle at the end: {s.final_mode}, {s.final_landed_state}, "
                     f"{'armed' if s.armed_at_end else 'disarmed'}")
    if control is not None:
        lines.append(f"  control: {control['text']}")
    for k, v in extra.items():
        lines.append(f"  {k}: {v}")
    if check is not None:
        lines.extend(f"  {line}" for line in check.lines())
    if K is not None:
        lines.extend(_gain_lines(K, states, inputs))
    sys.stdout.write("\n".join(lines) + "\n")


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


def check_lockstep(args: argparse.Namespace) -> None:
    """``--fast`` (the vehicle steps in lockstep: the embedded mock, or one at ``--url``) and ``--transport``.

    :func:`offboard.check_setpoint_clock` before anything is opened: ``ValueError`` (exit 2) for MAVSDK.
    """
    check_setpoint_clock(args.transport, lockstep=args.fast)


def warn_link(args: argparse.Namespace, config: FlightConfig) -> None:
    """Before the link is opened: ``offboard: warning: ...`` on stderr for a serial ``--url`` too slow for the
    streams of a flight at ``config.rate_hz`` (:func:`offboard._linkload.serial_load_warning`)."""
    if args.url is None:
        return
    from ._linkload import serial_load_warning

    text = serial_load_warning(args.url, config.rate_hz, config.echo.rate_hz)
    if text is not None:
        print(f"offboard: warning: {text}", file=sys.stderr)


def setpoint_rate_warning(summary: FlightSummary, rate_hz: float) -> str | None:
    """The summary's warning when setpoints went out well above the telemetry rate asked of the vehicle.

    The flight sends one setpoint per telemetry sample (or per missed period), so setpoints per second of the
    vehicle's clock (``summary.setpoint_rate_hz``) above :data:`SETPOINT_RATE_LIMIT` times ``rate_hz`` (Hz)
    mean that the vehicle's clock and the flight's disagree; ``None`` otherwise, and when nothing was tracked.
    """
    if summary.tracking_s <= 0 or not summary.setpoint_rate_hz > SETPOINT_RATE_LIMIT * rate_hz:
        return None
    return (f"setpoints went out at {summary.setpoint_rate_hz:.1f} Hz, well above the {rate_hz:g} Hz "
            "telemetry rate asked of the vehicle (one setpoint per sample): the vehicle's clock and the "
            "flight's disagree (a lockstep vehicle flown over MAVSDK, or a clock that runs fast), so the "
            "errors above are not those of the trajectory as meant")


async def start_embedded_mock(stack: contextlib.AsyncExitStack, args: argparse.Namespace,
                              vehicle: VehicleModel, limits: SetpointLimits) -> str:
    """Start the mock vehicle in this process (``--plant``, ``--alpha``, ``--seed``, ``--fast`` of ``args``).

    It accepts at least the setpoints the controller may send (``limits``); in lockstep, once setpoints stop
    (after tracking), it steps on its own in real time. Stopped when ``stack`` closes. Returns the URL that
    reaches it.
    """
    from sitl_mock import Limits, MockConfig, MockVehicle, plant_options_from_args

    d = Limits()
    accept = Limits(max(d.horizontal_m_s, limits.horizontal_speed_m_s),
                    max(d.vertical_m_s, limits.vertical_speed_m_s),
                    max(d.yaw_rate_rad_s, limits.yaw_rate_rad_s))
    mock = await stack.enter_async_context(MockVehicle(MockConfig(
        url="udpin://127.0.0.1:0", model=vehicle, rate_hz=args.rate, seed=args.seed, alpha=args.alpha,
        speed="fast" if args.fast else "realtime", limits=accept, plant=plant_options_from_args(args))))
    return f"udpout://127.0.0.1:{mock.address[1]}"


async def _fly(args: argparse.Namespace) -> int:
    if args.plot is not None:
        _check_plot_target(args.plot)
    vehicle, model_note, covers = _load_vehicle(args.model, args.rate)
    K, gain_note, weights, mu = _gain(args, vehicle)
    traj = _trajectory(args)
    fence, divergence = supervision(args)
    size = f"--size-x {args.size_x:g}, --size-y {args.size_y:g}, " if args.trajectory == "figure8" else ""
    fence.check_trajectory(traj, f"the {args.trajectory} trajectory ({size}--altitude {args.altitude:g})")
    limits = SetpointLimits(args.max_speed, args.max_vertical_speed, args.max_yaw_rate)
    controller = TrackingController(vehicle, K, traj, limits=limits)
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
    progress = _Progress(args.laps, args.period, not args.quiet)
    extra: dict[str, Any] = {"model": vehicle.name, "gain": gain_note, "transport": args.transport,
                             "trajectory": f"{args.trajectory}, {traj.duration_s:.2f} s, peak speed "
                             f"{traj.peak_speed_m_s:.2f} m/s"}
    async with contextlib.AsyncExitStack() as stack:
        url = args.url
        if url is None:
            url = await start_embedded_mock(stack, args, vehicle, limits)
            clock = "fast lockstep" if args.fast else "real time"
            extra["vehicle"] = (f"embedded mock {vehicle.name} on the {args.plant} plant ({clock}, "
                                f"alpha {args.alpha})")
        else:
            if args.fast:
                extra["vehicle"] = f"at {url}, in lockstep as --fast says"
            _preflight(args, vehicle, gain_note, traj, limits, abort, check, control)
        flight = Flight(_transport(args.transport, url), controller, config, log_path=log_path,
                        progress=progress)
        args.summary = flight.summary
        plot_error: str | None = None
        refused = False
        try:
            await flight.run()
        except ValueError:
            refused = True  # found before anything was commanded (a lockstep vehicle over MAVSDK): one line
            raise
        finally:
            progress.close()
            if getattr(args, "preflight", None):
                extra["preflight"] = args.preflight
            warning = setpoint_rate_warning(flight.summary, args.rate)
            if warning is not None:
                extra["warning"] = warning
            if (written := written_log(flight, args.log)) is not None:
                extra["log"] = written
            if not refused and args.plot is not None and log_path is not None and Path(log_path).exists():
                from ._report import plot_flight

                try:
                    plot_flight(log_path, args.plot, title=f"{vehicle.name}: {args.trajectory}")
                    extra["plot"] = f"written to {Path(args.plot).resolve()}"
                except (OSError, ValueError) as exc:
                    plot_error = f"cannot write --plot {args.plot}: {getattr(exc, 'strerror', None) or exc}"
            if not refused:
                _print_summary(flight.summary, as_json=args.json, extra=extra, K=K, vehicle=vehicle,
                               check=check, control=control)
            if tmp is not None:
                Path(tmp.name).unlink(missing_ok=True)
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


def show_preflight(args: argparse.Namespace, vehicle: VehicleModel, head: Sequence[str], check: GainCheck,
                   limits: SetpointLimits, abort: AbortLimits, tail: Sequence[str]) -> None:
    """The pre-flight summary of ``offboard fly`` and ``offboard excite`` (a vehicle over ``--url``).

    On stdout, before the flight (with ``--json`` it goes into the summary object as ``preflight``, a list of
    lines); stderr stays for the one line of an error and the warnings. Lines: the vehicle, ``head`` (what
    flies), the gain's margins, polytope and safety check, the setpoint and abort limits, ``tail``.
    """
    lines = [
        "pre-flight summary (nothing sent yet):",
        f"  vehicle: {args.url} over {args.transport}; model {vehicle.name!r} at {args.rate:g} Hz",
        *(f"  {line}" for line in head),
        *(f"  {line}" for line in check.lines()),
        f"  setpoint limits: horizontal {limits.horizontal_speed_m_s:g} m/s, vertical "
        f"{limits.vertical_speed_m_s:g} m/s, yaw rate {limits.yaw_rate_rad_s:g} rad/s",
        f"  aborts: {abort.describe()}; {Geofence.parse(args.geofence).describe()}; recovery up to "
        f"{args.recovery_timeout:g} s",
        *(f"  {line}" for line in tail),
    ]
    if args.json:
        args.preflight = lines
        return
    sys.stdout.write("\n".join(lines) + "\n")
    sys.stdout.flush()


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
    f.add_argument("--log", type=Path, metavar="FILE.csv", help="flight log, one row per control period")
    f.add_argument("--plot", type=Path, metavar="FILE.png",
                   help="flight picture: path, altitude, per-axis errors and velocities, phases (PNG)")
    f.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    f.add_argument("--quiet", action="store_true", help="no live progress line")
    f.add_argument("--verbose", action="store_true", help="log everything (vehicle messages, debug)")
    from ._cli_campaign import add_parser as add_campaign_parser

    add_campaign_parser(sub)
    add_plant_arguments(f)  # the embedded mock's plant
    f.set_defaults(run=_fly)
    from ._identify_cli import add_subcommands  # offboard excite, offboard identify

    add_subcommands(sub)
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
