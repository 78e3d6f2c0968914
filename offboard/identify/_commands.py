"""``offboard excite`` and ``offboard identify`` once parsed: fly an excitation, turn logs into a model.

``offboard excite`` flies :class:`offboard.identify.ExcitationController` through :class:`offboard.Flight`
(the machinery of ``offboard fly``, every safety rule included) and logs at the control rate (``--log``, our
CSV; ``--tlog``, the MAVLink telemetry log in pymavlink's format).

``offboard identify LOG...`` reads the logs (:mod:`offboard.logs`), identifies them
(:func:`rrlqr.identify.identify`) and writes a model file that ``rrlqr design``, ``rrlqr margin``,
``sitl-mock --model`` and ``offboard fly --model`` read, with an ``identification`` section. Before it
writes anything it designs the gain the model file asks for (closed form, ``mu = 1``) and requires the
default margins (:func:`rrlqr.require_margins`): a model whose own gain may not fly is refused with one
line and exit code 2. An axis refused for an implausible fit is one line on stderr with the reason; asked
for with ``--axes``, it is the error.

After the fit ``offboard identify`` says what comes next: the commands that turn the model file into a gain
and fly it (``rrlqr design`` for the knobs the file holds, or ``rrlqr tune`` with ``--no-tune``; then
``offboard fly``), that nothing was written without ``--output``, how to log faster when a log is slower
than half the model's rate (PX4's logger topics, the MAVLink stream rate, or our own log), and that an
axis's best held-out fit lies at the largest delay tried (the loop may lag more than ``--max-delay``
reaches). In JSON they are the keys ``hints`` and ``next``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np

from rrlqr.validation import as_positive_scalar

from .. import _cli_common as common
from ..flight import AbortLimits, Flight, FlightConfig, SetpointLimits
from ..logs import TlogWriter, read_log
from ..transports import open_transport
from ._excite import ExcitationController, parse_axes

__all__ = ["plot_identification", "run_excite", "run_identify"]


# --- excite ------------------------------------------------------------------------------------------------
async def run_excite(args: argparse.Namespace) -> int:
    """``offboard excite`` once parsed: check, fly the excitation (embedded mock or ``--url``), summarize."""
    for name in ("rate", "stale_after", "connect_timeout", "min_altitude", "saturation_timeout",
                 "recovery_timeout", "box"):
        as_positive_scalar(f"--{name.replace('_', '-')}", getattr(args, name))
    abort_error = 1.5 * args.box if args.abort_error is None else as_positive_scalar("--abort-error",
                                                                                      args.abort_error)
    if args.rate > 250:
        raise ValueError("--rate must be at most 250 Hz")
    common.check_lockstep(args)
    if args.tlog is not None and args.transport != "pymavlink":
        raise ValueError("--tlog needs --transport pymavlink (it records the packets of that link)")
    axes = parse_axes(args.axes)
    fence, divergence = common.supervision(args)
    limits = SetpointLimits(args.max_speed, args.max_vertical_speed, args.max_yaw_rate)
    controller = ExcitationController(axes, signal=args.signal, amplitude=args.amplitude,
                                      duration_s=args.duration, box_m=args.box, altitude_m=args.altitude,
                                      dt=1.0 / args.rate, limits=limits, seed=args.seed)
    fence.check_plan(f"the excitation (--box {args.box:g} m around the hover point at --altitude "
                     f"{args.altitude:g} m)", *controller.reach_m())
    # offboard fly's abort rules; the error is the distance from the hover point, which an excitation
    # moves by design: the divergence test counts only beyond the box
    abort = AbortLimits(min_altitude_m=args.min_altitude, abort_error_m=abort_error,
                        saturation_timeout_s=args.saturation_timeout, divergence_floor_m=args.box,
                        **divergence)
    config = FlightConfig(rate_hz=args.rate, stale_after_s=args.stale_after,
                          connect_timeout_s=args.connect_timeout, recovery_timeout_s=args.recovery_timeout,
                          abort=abort, geofence=fence, lockstep=args.fast)
    vehicle, _, covers = common.load_vehicle_and_notes(args.model, args.rate)
    # the feedback this flight flies is the position hold: checked as a gain is, on a coarser sampling of
    # the simplex (vertices, edge midpoints, centroid and 21 samples) for its 1 + 2 * axes regimes
    check = common.gain_check(args, vehicle, controller.hold_gains(vehicle.layout),
                              what="the excitation's position hold", covers=covers, points=21)
    common.warn_link(args, config)
    duration = float(controller.trajectory.duration_s)
    progress = common.Progress(1, duration, not args.quiet)
    extra: dict[str, Any] = {"excitation": f"{args.signal}, {args.amplitude:g} per axis for "
                             f"{args.duration:g} s on {', '.join(axes)}, box {args.box:g} m",
                             "position hold": controller.hold_text()}
    control = controller.describe_control()
    tlog = None
    async with contextlib.AsyncExitStack() as stack:
        url = args.url
        if url is None:
            url, extra["vehicle"] = await common.start_embedded_mock(stack, args, vehicle, limits)
        else:
            if args.fast:
                extra["vehicle"] = f"at {url}, in lockstep as --fast says"
            common.show_preflight(args, vehicle, [f"position hold: {controller.hold_text()}",
                                                  f"control: {control['text']}"], check, limits, abort,
                                  [f"excitation: {extra['excitation']}, {duration:.1f} s in all, at "
                                   f"{args.altitude:g} m above the take-off point"])
        transport = open_transport(args.transport, url)
        if args.tlog is not None:
            tlog = TlogWriter(args.tlog)
            transport.packet_sink = tlog  # type: ignore[attr-defined]
        flight = Flight(transport, controller, config,  # type: ignore[arg-type]
                        log_path=args.log, progress=progress)

        def finish(refused: bool) -> None:
            if tlog is not None:
                tlog.close()
                extra["tlog"] = f"{args.tlog} ({tlog.packets} packets)"
            common.summary_extras(args, flight, extra)
            if not refused:
                common.print_summary(flight.summary, as_json=args.json, extra=extra, check=check,
                                     control=control)

        await common.fly_then(flight, progress, finish)
    return 0 if flight.summary.completed else 1


# --- identify ----------------------------------------------------------------------------------------------
def _tuned(result: Any, model_file: dict[str, Any]) -> tuple[Any, dict[str, Any] | None, str | None]:
    """Tune the closed form for the identified model (:func:`rrlqr.tuning.tune`); write the knobs into
    ``model_file`` (its ``Q``, ``R``, ``mu`` and a ``tuning`` section). Returns (margins, tuning, refusal)."""
    from rrlqr import UnsafeGainError
    from rrlqr.tuning import tune

    try:
        tr = tune(result.vehicle(), design="closed")
    except UnsafeGainError as exc:
        return None, None, ("model refused, not written: no tuned gain for the identified model may fly: "
                            f"{exc}")
    tuned = tr.vehicle()
    model_file.update(Q=tuned.weights.Q.tolist(), R=tuned.weights.R.tolist(), mu=float(tuned.mu),
                      form="closed")
    tuning = {"design": "closed", "knobs": tr.knobs.as_dict(), "knobs_text": tr.knobs.describe(),
              "criterion_m": tr.criterion_m, "trajectory": "the default figure-8 of offboard fly",
              "requirements": {"gain_margin": tr.requirements.gain_margin,
                               "delay_margin_steps": tr.requirements.delay_margin_steps},
              "margins": tr.margins.as_dict(), "candidates": tr.evaluated}
    model_file["tuning"] = tuning
    return tr.margins, tuning, None


def _text(result: Any, margins: Any = None, refusal: str | None = None,
          tuning: dict[str, Any] | None = None) -> str:
    lines = [r.describe() for r in result.axes.values()]
    p = result.polytope
    lines.append(f"polytope: covers the {p.description}; the {len(p.covered)} estimate(s): "
                 f"{100 * p.coverage:.0f} % inside")
    lines.append(f"model: {result.model.n} states ({', '.join(result.layout.states)}), "
                 f"{result.model.m} inputs")
    what = "design check (closed form, mu 1)"
    if tuning is not None:
        lines.append(f"tuned (rrlqr tune, closed form, {tuning['candidates']} candidates): "
                     f"{tuning['knobs_text']}; worst RMS {tuning['criterion_m']:.4f} m on the model's "
                     "polytope for the default 8")
        what = "tuned gain"
    if margins is not None:
        lines.append(f"{what}: {margins.describe()}")
    if refusal is not None:
        lines.append(f"{what}: {refusal}")
    lines.extend(f"note: {n}" for n in result.notes)
    return "\n".join(lines) + "\n"


#: How to log faster, per log type (a log slower than half the model's rate: :func:`_slow_log_hints`). PX4's
#: logger writes vehicle_local_position and vehicle_local_position_setpoint every 100 ms and
#: trajectory_setpoint every 200 ms; no SDLOG_PROFILE bit changes that (its high-rate and system
#: identification bits add attitude, rate and actuator topics), the topic file on the SD card does.
_LOG_FASTER = {
    ".ulg": "PX4's logger writes vehicle_local_position and vehicle_local_position_setpoint at 10 Hz and "
            "trajectory_setpoint at 5 Hz by default, and no SDLOG_PROFILE bit raises them (high rate and "
            "system identification add attitude, rates and actuators); list them in "
            "etc/logging/logger_topics.txt on the SD card, one '<topic> <interval ms>' a line: "
            "'vehicle_local_position 10', 'vehicle_local_position_setpoint 10', 'trajectory_setpoint 10' "
            "(older PX4 releases then log only the file's topics: list the others you need), or fly the "
            "excitation with offboard excite --log, which logs at the control rate",
    ".tlog": "LOCAL_POSITION_NED came at that rate: ask for it faster (MAV_CMD_SET_MESSAGE_INTERVAL, which "
             "offboard excite sends for its --rate and --tlog records, or 'mavlink stream -u <port> -s "
             "LOCAL_POSITION_NED -r 100' in the PX4 shell)",
    ".csv": "telemetry came at that rate: offboard excite --rate sets the control, telemetry and log rate",
}
_LOG_FASTER[".ulog"] = _LOG_FASTER[".ulg"]


def _slow_log_hints(paths: list[Path], series: list[Any], rate_hz: float) -> list[str]:
    """A hint per log sampled slower than half ``rate_hz`` (Hz, the model's rate): how to log faster."""
    out = []
    for path, s in zip(paths, series, strict=True):
        t = np.asarray(s.time_s, dtype=float)
        if len(t) < 2:
            continue
        log_hz = 1.0 / float(np.median(np.diff(t)))
        if log_hz < rate_hz / 2:
            how = _LOG_FASTER.get(path.suffix.lower(), "log it faster")
            out.append(f"{path.name} is sampled at {log_hz:.3g} Hz, the model runs at {rate_hz:g} Hz: {how}")
    return out


def _delay_hints(axes: dict[str, Any], bound_steps: int, dt: float) -> list[str]:
    """A hint per axis whose best held-out fit (at its order) is at the largest delay tried, ``bound_steps``
    (samples of ``dt`` s): the loop may lag more than the search reached."""
    from rrlqr.identify import MAX_DELAY_STEPS

    if bound_steps < 1:
        return []
    out = []
    for axis, r in axes.items():
        tried = [c for c in r.candidates if c[0] == r.order and math.isfinite(c[2])]
        if not tried or max(tried, key=lambda c: (c[2], -c[1]))[1] < bound_steps:
            continue
        if bound_steps < MAX_DELAY_STEPS:
            reach = f"try --max-delay {min(2 * bound_steps, MAX_DELAY_STEPS) * dt:g}"
        else:
            reach = f"that is the largest delay the fit can try ({MAX_DELAY_STEPS} samples)"
        out.append(f"{axis}: the best held-out fit is at the largest delay tried, {bound_steps} sample(s) "
                   f"({bound_steps * dt:g} s, --max-delay): the loop may lag more than that; {reach}")
    return out


def _next_commands(args: argparse.Namespace) -> list[str]:
    """The commands after a model file was made: a gain from it, then the flight (shell-quoted)."""
    model = args.output if args.output is not None else Path("MODEL.json")
    gain = model.with_name(f"{model.stem}_gain.json")
    m, g = shlex.quote(str(model)), shlex.quote(str(gain))
    if args.no_tune:
        first = f"rrlqr tune {m} --output {g}  (choose the knobs and design the gain)"
    else:
        first = f"rrlqr design --model {m} --format json --output {g}  (the gain of the tuned knobs in {m})"
    return [first, f"offboard fly --model {m} --gain {g} --rate {args.rate:g}"]


def _multipliers(option: str, text: str | None) -> tuple[float, float]:
    """``LOW,HIGH`` multipliers, ``0 < LOW <= 1 <= HIGH``; (1, 1) when not given."""
    if text is None:
        return 1.0, 1.0
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{option} must be LOW,HIGH (two numbers), got {text!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= 1 <= hi):
        raise ValueError(f"{option} must satisfy 0 < LOW <= 1 <= HIGH, got {text!r}")
    return lo, hi


def _once(named: set[str], text: str) -> str | None:
    """``text`` the first time it labels a plot (added to ``named``), ``None`` after: one legend entry."""
    if text in named:
        return None
    named.add(text)
    return text


def plot_identification(result: Any, png_path: str | Path) -> dict[str, list[str]]:
    """Measured and simulated velocity per axis, and the envelope of the polytope's vertices where it has one.

    The envelope (min and max over the vertices' simulations) is drawn, and named in the legend, only where
    the vertices' simulations differ: a polytope that is one point on an axis has no envelope there. Needs
    the ``plot`` extra (matplotlib); uses the Agg backend.

    Returns
    -------
    dict of str to list of str
        Per axis, the labels of its legend.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rrlqr.identify import simulate
    from rrlqr.vehicles import AXES

    dt = result.model.dt
    axes = list(result.axes)
    fig, plots = plt.subplots(len(axes), 1, figsize=(11, 3.2 * len(axes)), squeeze=False)
    bounds = np.cumsum([0] + [s.n_coefficients for s in result.structures])
    legends: dict[str, list[str]] = {}
    for k, (axis, ax) in enumerate(zip(axes, plots[:, 0], strict=True)):
        st = result.structures[k]
        sl = slice(bounds[k], bounds[k + 1])
        c = AXES.index(axis)
        t0 = 0.0
        named: set[str] = set()
        for segs in result.segments.values():
            for seg in segs:
                u, y = seg.setpoint[:, c], seg.rates[:, c]
                t = t0 + dt * np.arange(len(u))
                sims = np.array([simulate(v[sl], st.order, st.delay_steps, u, y[0])
                                 for v in result.polytope.vertices])
                nom = simulate(result.polytope.nominal[sl], st.order, st.delay_steps, u, y[0])
                low, high = sims.min(axis=0), sims.max(axis=0)
                if np.any(high - low > 1e-9 * max(1.0, float(np.max(np.abs(sims))))):
                    ax.fill_between(t, low, high, color="tab:orange", alpha=0.3, lw=0,
                                    label=_once(named, "polytope envelope"))
                ax.plot(t, u, color="0.6", lw=0.5, label=_once(named, "setpoint"))
                ax.plot(t, y, color="tab:blue", lw=0.9, label=_once(named, "measured"))
                ax.plot(t, nom, color="tab:red", lw=0.9, ls="--", label=_once(named, "simulated (nominal)"))
                t0 = t[-1] + 1.0
        r = result.axes[axis]
        poles = (f", damping {r.damping:.2f}, wn {r.natural_frequency_rad_s:.2f} rad/s" if r.complex_poles
                 else "")
        ax.set_title(f"{axis}: order {r.order}, delay {r.delay_steps}, gain {r.gain:.3f}, "
                     f"tau {r.time_constant_s:.3f} s{poles}, held-out fit {r.fit_percent:.1f} %", fontsize=9)
        ax.set_ylabel("m/s" if axis != "yaw_rate" else "rad/s")
        legend = ax.legend(fontsize=7, loc="upper right")
        legends[axis] = [text.get_text() for text in legend.get_texts()]
    plots[-1, 0].set_xlabel("time in the airborne data (s, segments side by side)")
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
    return legends


async def run_identify(args: argparse.Namespace) -> int:
    """``offboard identify`` once parsed: read the logs, fit, check the gain, write the model file, say what
    comes next."""
    from rrlqr.identify import identify

    as_positive_scalar("--rate", args.rate)
    if not (math.isfinite(args.max_delay) and args.max_delay >= 0):
        raise ValueError("--max-delay must be a non-negative number of seconds")
    if args.vertices < 2 * args.max_order + 1:
        raise ValueError(f"--vertex-cap must be at least {2 * args.max_order + 1} for --max-order "
                         f"{args.max_order} (a region of {2 * args.max_order} coefficients per axis)")
    if args.windows < 1:
        raise ValueError("--windows must be >= 1")
    confidence = args.confidence / 100.0 if 1.0 < args.confidence < 100.0 else args.confidence
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"--confidence must be a fraction in (0, 1) or a percentage, got "
                         f"{args.confidence:g}")
    if not (math.isfinite(args.min_fit) and args.min_fit < 100):
        raise ValueError("--min-fit must be a percentage below 100")
    gain_range = _multipliers("--gain-range", args.gain_range)
    tau_range = _multipliers("--tau-range", args.tau_range)
    dt = 1.0 / args.rate
    from rrlqr.identify import MAX_DELAY_STEPS

    max_delay_steps = round(args.max_delay / dt)
    if max_delay_steps > MAX_DELAY_STEPS:
        raise ValueError(f"--max-delay must be at most {MAX_DELAY_STEPS * dt:g} s ({MAX_DELAY_STEPS} samples "
                         f"at --rate {args.rate:g}), got {args.max_delay:g}")
    axes = parse_axes(args.axes) if args.axes else None
    series = [read_log(p, report=lambda line: print(f"offboard identify: {line}", file=sys.stderr))
              for p in args.logs]
    from tqdm import tqdm

    with tqdm(total=len(axes) if axes else 4, desc="identify", unit="step", leave=False,
              disable=None, file=sys.stderr) as bar:
        def progress(msg: str) -> None:
            bar.set_postfix_str(msg)
            bar.update(1)

        def run(max_order: int) -> Any:
            return identify(series, dt=dt, axes=axes, max_order=max_order,
                            max_delay_steps=max_delay_steps, windows=args.windows,
                            kind=args.polytope, max_vertices=args.vertices, confidence=confidence,
                            gain_range=gain_range, tau_range=tau_range, min_fit_percent=args.min_fit,
                            name=args.name, progress=progress)

        result = run(args.max_order)
    for axis, why in result.refused.items():
        print(f"offboard identify: refused axis {axis}: {why}", file=sys.stderr)
    from rrlqr import UnsafeGainError

    refusal = None
    model_file = result.model_file(name=args.name)
    tuning = None
    if args.no_tune:
        try:
            margins = result.check_design()
        except UnsafeGainError as exc:
            margins, refusal = None, f"model refused, not written: {exc}"
    else:
        margins, tuning, refusal = _tuned(result, model_file)
        second = [a for a, r in result.axes.items() if r.order == 2]
        if refusal is not None and second:
            # A second-order model knows its loop's shape exactly, and the gain it admits can lean on that
            # (opposite weights on consecutive velocity samples: a derivative the vehicle's own loop does
            # not survive). The first-order models of the same data, with their confidence regions, are
            # the more honest model to design on: try them before refusing.
            simpler = run(1)
            simpler_file = simpler.model_file(name=args.name)
            m1, t1, r1 = _tuned(simpler, simpler_file)
            if r1 is None:
                simpler.notes.append(f"no tuned gain of the second-order model ({', '.join(second)}) may fly "
                                     f"({refusal.removeprefix('model refused, not written: ')}); the "
                                     "first-order models of the same data are written instead")
                simpler_file["identification"]["notes"] = list(simpler.notes)
                result, model_file, margins, tuning, refusal = simpler, simpler_file, m1, t1, None
    if refusal is None and args.output is not None:
        try:
            args.output.write_text(json.dumps(model_file, indent=1) + "\n")
        except OSError as exc:
            raise ValueError(f"cannot write {args.output}: {exc.strerror or exc}") from None
    hints = [*_slow_log_hints(list(args.logs), series, args.rate),
             *_delay_hints(result.axes, max_delay_steps, dt)]
    steps = [] if refusal is not None else _next_commands(args)
    if refusal is None and args.output is None:
        hints.insert(0, "nothing written: add --output MODEL.json to write the model file the next commands "
                     "read")
    if args.format == "json":
        out = {"identification": model_file["identification"], "states": model_file["states"],
               "inputs": model_file["inputs"], "dt": dt,
               "design_check": {"refused": refusal} if margins is None else margins.as_dict(),
               "tuning": tuning,
               "output": None if args.output is None or refusal else str(args.output),
               "hints": hints, "next": steps}
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        sys.stdout.write(_text(result, margins, refusal, tuning) +
                         (f"model file: {args.output}\n" if args.output and not refusal else "") +
                         "".join(f"hint: {h}\n" for h in hints) + "".join(f"next: {c}\n" for c in steps))
    if args.plot is not None:
        plot_identification(result, args.plot)
    if refusal is not None:  # what was found is printed above; the refusal is the one error line
        raise ValueError(refusal)
    return 0
