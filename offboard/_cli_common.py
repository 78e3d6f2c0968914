"""What the commands that fly a vehicle share: ``offboard fly`` and ``offboard excite``.

Their exit codes and help texts, the gain-check and supervision options, and the steps both take once their
options are parsed: the vehicle model (:func:`load_vehicle`), the gain check before arming
(:func:`gain_check`), the pre-flight summary for a vehicle over ``--url`` (:func:`show_preflight`), the
embedded mock vehicle (:func:`start_embedded_mock`, the one place that loads :mod:`sitl_mock`, and only when
it is used), the live progress line (:class:`Progress`) and the summary at the end (:func:`print_summary`).
The command-line modules (:mod:`offboard.cli`, :mod:`offboard.identify.cli`) parse and call these.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from mavwire import CHANGE_ANNOUNCEMENT
from rrlqr import DEFAULT_REQUIREMENTS, MarginRequirements, UnsafeGainError, load_model_file, read_mapping
from rrlqr.vehicles import (
    DEFAULT_STATES,
    STATE_LABELS,
    VEHICLES,
    VehicleModel,
    get_vehicle,
    px4,
    vehicle_from_file,
)

from .flight._controller import SetpointLimits
from .flight._flight import (
    ENTRY_RULE,
    RECOVERY_BAND_M,
    Flight,
    FlightConfig,
    FlightSummary,
    change_response,
)
from .flight._gaincheck import GainCheck, check_gain
from .flight._supervisor import DIVERGENCE_DEFAULT, AbortLimits, Geofence, divergence_limits
from .transports._transport import check_setpoint_clock

__all__ = ["EXIT_CODES", "FAST_HELP", "SETPOINT_RATE_LIMIT", "TRANSPORT_HELP", "URL_HELP", "EmbeddedMock",
           "Progress", "add_gain_check_arguments", "add_supervision_arguments", "change_extra",
           "check_lockstep", "fly_then", "gain_check", "load_vehicle", "load_vehicle_and_notes",
           "print_summary", "setpoint_rate_warning", "show_preflight", "start_embedded_mock",
           "summary_extras", "supervision", "warn_link", "written_log"]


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
    return load_vehicle_and_notes(spec, rate_hz)[0]


def load_vehicle_and_notes(spec: str, rate_hz: float) -> tuple[VehicleModel, str | None, str | None]:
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


class Progress:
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


def written_log(flight: Flight, path: Path | None) -> str | None:
    """``"written to PATH (N rows)"`` when ``flight`` wrote its log to ``path`` (``--log``), else ``None``."""
    if path is None or flight.log_rows == 0:
        return None
    return f"written to {Path(path).resolve()} ({flight.log_rows} rows)"


def print_summary(s: FlightSummary, *, as_json: bool, extra: dict[str, Any], K: np.ndarray | None = None,
                   vehicle: VehicleModel | None = None, check: GainCheck | None = None,
                   control: dict[str, Any] | None = None) -> None:
    """The summary of what happened: parts of the flight that never took place are left out.

    With ``K`` (and the ``vehicle`` whose layout names its columns and rows) the gain flown is shown too;
    with ``check`` its margins, its polytope and whether the safety check passed or was overridden (in JSON:
    ``margins``, an object, and ``safety_check``); with ``control`` (:func:`describe_control`) which axes
    the gain flies and which are held (in JSON: ``control``, that object). The maximum position error is
    the one after the entry transient (``max_position_error_m``); the entry's own is given apart
    (``entry_position_error_m``, over ``entry_transient_s``; :data:`offboard.flight.ENTRY_RULE`).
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


def check_lockstep(args: argparse.Namespace) -> None:
    """``--fast`` (the vehicle steps in lockstep: the embedded mock, or one at ``--url``) and ``--transport``.

    :func:`offboard.check_setpoint_clock` before anything is opened: ``ValueError`` (exit 2) for MAVSDK.
    """
    check_setpoint_clock(args.transport, lockstep=args.fast)


def warn_link(args: argparse.Namespace, config: FlightConfig) -> None:
    """Before the link is opened: ``offboard: warning: ...`` on stderr for a serial ``--url`` too slow for the
    streams of a flight at ``config.rate_hz`` (:func:`offboard.transports._linkload.serial_load_warning`)."""
    if args.url is None:
        return
    from .transports._linkload import serial_load_warning

    text = serial_load_warning(args.url, config.rate_hz, config.echo.rate_hz)
    if text is not None:
        print(f"offboard: warning: {text}", file=sys.stderr)


async def fly_then(flight: Flight, progress: Progress, finish: Callable[[bool], None]) -> None:
    """Run ``flight``; whatever happens, close the progress line and call ``finish(refused)`` (the summary).

    ``refused`` is true when the flight refused to start (a ``ValueError`` before anything was commanded,
    such as a lockstep vehicle over MAVSDK): the error line says it all, no summary follows.
    """
    refused = False
    try:
        await flight.run()
    except ValueError:
        refused = True
        raise
    finally:
        progress.close()
        finish(refused)


def summary_extras(args: argparse.Namespace, flight: Flight, extra: dict[str, Any]) -> None:
    """Add to the summary's ``extra`` lines what the flight left to say: the pre-flight summary (with
    ``--json``), a setpoint rate that disagrees with the telemetry rate, the log written."""
    if getattr(args, "preflight", None):
        extra["preflight"] = args.preflight
    warning = setpoint_rate_warning(flight.summary, args.rate)
    if warning is not None:
        extra["warning"] = warning
    if (written := written_log(flight, args.log)) is not None:
        extra["log"] = written
    change = change_extra(flight, text=not getattr(args, "json", False))
    if change is not None:
        extra["vehicle change"] = change


def change_extra(flight: Flight, *, text: bool = True) -> Any:
    """How tracking answered the first change of the vehicle it announced while tracking (the mock's
    ``--change``), as a line (``text``) or a dict (:func:`offboard.flight.change_response` and the
    announcement); ``None`` without one."""
    said = [(t, msg) for t, _, msg in flight.summary.vehicle_messages
            if msg.startswith(CHANGE_ANNOUNCEMENT) and math.isfinite(t)]
    if not said:
        return None
    t_change, msg = said[0]
    r = change_response(*flight.tracking_errors, t_change)
    if not text:
        return {"announced": msg, "t_ref_s": t_change, **r}
    rec = r["recovery_s"]
    rec_text = ("never left the band" if rec == 0 else "not recovered by the end" if math.isinf(rec)
                else f"{rec:.2f} s")
    return (f"{msg!r} at {t_change:.2f} s of the trajectory: RMS before {r['rms_before_m']:.4f} m, after "
            f"{r['rms_after_m']:.4f} m, max after {r['max_after_m']:.4f} m; back within "
            f"{RECOVERY_BAND_M * 100:g} cm: {rec_text}")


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


class EmbeddedMock(NamedTuple):
    """A mock vehicle started in this process: the URL that reaches it, and what it is in words."""

    url: str
    description: str


async def start_embedded_mock(stack: contextlib.AsyncExitStack, args: argparse.Namespace,
                              vehicle: VehicleModel, limits: SetpointLimits) -> EmbeddedMock:
    """Start the mock vehicle in this process (``--plant``, ``--alpha``, ``--seed``, ``--fast`` of ``args``).

    The only place of the flying commands that imports :mod:`sitl_mock`, when it is called: a flight over
    ``--url`` loads no mock code. The vehicle accepts at least the setpoints the controller may send
    (``limits``); in lockstep, once setpoints stop (after tracking), it steps on its own, faster than real
    time while it flies its Hold and Land itself (:class:`sitl_mock.MockConfig`, ``fast_idle_s``).
    Stopped when ``stack`` closes. Returns the URL that reaches it and the summary's line on it (the plant
    it flies, its clock, its alpha).
    """
    from sitl_mock import Limits, MockConfig, MockVehicle, plant_options_from_args

    d = Limits()
    accept = Limits(max(d.horizontal_m_s, limits.horizontal_speed_m_s),
                    max(d.vertical_m_s, limits.vertical_speed_m_s),
                    max(d.yaw_rate_rad_s, limits.yaw_rate_rad_s))
    mock = await stack.enter_async_context(MockVehicle(MockConfig(
        url="udpin://127.0.0.1:0", model=vehicle, rate_hz=args.rate, seed=args.seed, alpha=args.alpha,
        speed="fast" if args.fast else "realtime", limits=accept, plant=plant_options_from_args(args))))
    clock = "fast lockstep" if args.fast else "real time"
    return EmbeddedMock(f"udpout://127.0.0.1:{mock.address[1]}",
                        f"embedded mock: {mock.plant_description} ({clock}, alpha {args.alpha})")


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
