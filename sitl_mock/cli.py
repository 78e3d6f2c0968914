"""``sitl-mock``: run the mock vehicle until SIGINT or SIGTERM.

Usage::

    sitl-mock [--url URL ...] [--model NAME|FILE] [--rate HZ] [--seed S]
              [--alpha fixed:...|random|script:FILE] [--offboard-loss-timeout S] [--failsafe hold|land]
              [--datalink-loss-timeout S] [--datalink-loss-action land|hold|none] [--speed realtime|fast]
              [--log FILE] [--process-noise STD] [--measurement-noise STD] [--allow-remote] [-v]
              [--plant linear|multirotor|MODULE:FACTORY] [--airframe px4-sih|hummingbird|crazyflie|FILE]
              [--mass-scale X] [--drag-scale X] [--motor-tau-scale X] [--thrust-scale X]
              [--wind none|constant:N,E,D|dryden:M] [--autopilot px4|pid]
              [--change T:KEY=VALUE[,KEY=VALUE...] ...]

``--url`` may be repeated (one link each, as PX4's MAVLink instances: e.g. a ground station and an offboard
computer), in MAVSDK's forms ``udpin://``, ``udpout://``, ``tcpin://``, ``tcpout://HOST:PORT`` and
``serial:///dev/DEVICE:BAUD`` (``serial_flowcontrol://`` with RTS/CTS). Prints one line saying where it
talks, then runs. Bad input: one line on stderr, exit code 2; a missing optional extra (``--plant
multirotor`` without ``sim``): exit code 4. ``--plant MODULE:FACTORY`` flies a plant of your own
(:class:`sitl_mock.Plant`), made by the factory ``FACTORY`` of the importable module ``MODULE``.
``--change`` (repeatable) changes the true vehicle from ``T`` s after its first arming on (the mock's
simulated clock): multirotor keys ``mass_scale``, ``thrust_scale``, ``drag_scale``, ``motor_tau_scale``
(factors on the nominal airframe) and ``wind``, linear key ``alpha`` (:mod:`sitl_mock._changes`).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys
from collections.abc import Sequence

from mavwire import add_plant_arguments
from rrlqr.cli import OneLineParser, name_options
from rrlqr.validation import MissingExtraError, as_positive_scalar

from ._config import MAX_RATE_HZ, MockConfig
from ._mock import MockVehicle
from ._plant_options import plant_options_from_args

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="sitl-mock", description="A MAVLink mock vehicle flying the uncertain model "
                                              "with PX4's offboard semantics.")
    p.add_argument("--url", action="append", default=None, metavar="URL",
                   help="a link, repeatable: udpout://HOST:PORT (send to a listening ground station; default "
                        "udpout://127.0.0.1:14540), udpin://HOST:PORT (listen), tcpin://HOST:PORT (TCP "
                        "server), tcpout://HOST:PORT (TCP client), serial:///dev/DEVICE:BAUD (BAUD in bit/s, "
                        "default 57600) or serial_flowcontrol:///dev/DEVICE:BAUD (with RTS/CTS)")
    p.add_argument("--model", default="px4", metavar="NAME|FILE",
                   help="vehicle model: px4, quadrotor, or a model file (JSON/TOML)")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ",
                   help="LOCAL_POSITION_NED/ATTITUDE rate, Hz (at most 250)")
    p.add_argument("--seed", type=int, default=0, metavar="N",
                   help="seed of random alpha and noise (integer)")
    p.add_argument("--alpha", default="random", help="uncertainty: fixed[:a1,...,aV] | random | script:FILE")
    p.add_argument("--offboard-loss-timeout", type=float, default=1.0, metavar="S",
                   help="COM_OF_LOSS_T: setpoint silence before the failsafe, s")
    p.add_argument("--failsafe", choices=("hold", "land"), default="hold", help="action on offboard loss")
    p.add_argument("--datalink-loss-timeout", type=float, default=10.0, metavar="S",
                   help="COM_DL_LOSS_T: no setpoint or heartbeat on any link for this long in the air, s")
    p.add_argument("--datalink-loss-action", choices=("land", "hold", "none"), default="land",
                   help="NAV_DLL_ACT: action on data-link loss")
    p.add_argument("--speed", choices=("realtime", "fast"), default="realtime",
                   help="realtime: physics on the wall clock; fast: lockstep, one step per setpoint")
    p.add_argument("--preflight-failure", default=None, metavar="TEXT",
                   help="simulate a failed preflight check: every arming request is denied with TEXT")
    p.add_argument("--log", default=None, metavar="FILE", help="CSV log of every step")
    p.add_argument("--process-noise", type=float, default=0.0, metavar="STD",
                   help="velocity process noise per step (standard deviation), m/s")
    p.add_argument("--measurement-noise", type=float, default=0.0, metavar="STD",
                   help="noise on reported values (standard deviation), in each state's unit: m, m/s, rad")
    p.add_argument("--allow-remote", action="store_true", help="allow a non-loopback host")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-v info, -vv debug)")
    add_plant_arguments(p)
    return p


#: MockConfig's field names as the options that set them, for error messages.
_OPTIONS = {"rate_hz": "--rate", "offboard_loss_timeout_s": "--offboard-loss-timeout",
            "datalink_loss_timeout_s": "--datalink-loss-timeout",
            "datalink_loss_action": "--datalink-loss-action",
            "process_noise_std": "--process-noise", "measurement_noise_std": "--measurement-noise",
            "allow_remote": "--allow-remote", "log_path": "--log", "preflight_failure": "--preflight-failure",
            "seed": "--seed", "alpha": "--alpha", "failsafe": "--failsafe", "speed": "--speed",
            "model": "--model", "URL": "--url"}


def _check(args: argparse.Namespace) -> None:
    """The numeric options, checked under their own names before the configuration is built."""
    rate = as_positive_scalar("--rate", args.rate)
    if rate > MAX_RATE_HZ:
        raise ValueError(f"--rate must be at most {MAX_RATE_HZ:g} Hz, got {rate:g}")
    as_positive_scalar("--offboard-loss-timeout", args.offboard_loss_timeout)
    as_positive_scalar("--datalink-loss-timeout", args.datalink_loss_timeout)
    for name in ("process_noise", "measurement_noise"):
        value = getattr(args, name)
        if not value >= 0 or value == float("inf"):
            raise ValueError(f"--{name.replace('_', '-')} must be a finite number >= 0, got {value:g}")
    if args.seed < 0:
        raise ValueError(f"--seed must be an integer >= 0, got {args.seed}")


def _given(argv: Sequence[str], option: str) -> bool:
    """Whether ``option`` is on the command line (options are never abbreviated: its exact spelling)."""
    for token in argv:
        if token == "--":
            return False
        if token == option or token.startswith(option + "="):
            return True
    return False


def _check_model_for_plant(args: argparse.Namespace, argv: Sequence[str]) -> None:
    """``--model`` is what the linear plant flies; the multirotor flies ``--airframe``: refused with it."""
    if args.plant == "multirotor" and _given(argv, "--model"):
        raise ValueError("--model applies to the linear plant: --plant multirotor flies --airframe (a "
                         "built-in or a file of rotorpy parameters), leave --model out")


async def _serve(vehicle: MockVehicle) -> None:
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    await vehicle.serve(stop)


def _where(mode: str, url: str, local: tuple[str, int], client: str | None, dest: str) -> str:
    host, port = local
    if mode == "udpout":
        text = f"sending to {dest} from {host}:{port}"
    elif mode == "tcpout":
        text = f"connecting to {dest}"
    elif mode == "serial":
        text = f"on serial port {host} at {port} baud"
    else:
        text = f"listening on {host}:{port}"
    bound = url if mode not in ("udpin", "tcpin") else f"{mode}://{host}:{port}"
    return f"{text} ({bound}); ground station: {client or 'at the other end of the line'}"


async def _run(cfg: MockConfig) -> None:
    async with MockVehicle(cfg) as vehicle:
        parts = [_where(link.endpoint.mode, link.url, local, client,
                        f"{link.endpoint.host}:{link.endpoint.port}")
                 for link, local, client in zip(vehicle.links, vehicle.addresses, vehicle.client_urls,
                                                strict=True)]
        print(f"sitl-mock: {vehicle.plant_description}, {'; '.join(parts)}; {cfg.speed}, {cfg.rate_hz:g} Hz",
              flush=True)
        await _serve(vehicle)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sitl-mock`` (``python -m sitl_mock``); returns the exit code."""
    parser = _parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    logging.basicConfig(level=(logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)],
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        _check(args)
        _check_model_for_plant(args, argv)
        cfg = MockConfig(links=tuple(args.url or ()), model=args.model, rate_hz=args.rate, seed=args.seed,
                         alpha=args.alpha,
                         offboard_loss_timeout_s=args.offboard_loss_timeout, failsafe=args.failsafe,
                         datalink_loss_timeout_s=args.datalink_loss_timeout,
                         datalink_loss_action=args.datalink_loss_action,
                         speed=args.speed, process_noise_std=args.process_noise,
                         measurement_noise_std=args.measurement_noise, log_path=args.log,
                         allow_remote=args.allow_remote, preflight_failure=args.preflight_failure,
                         plant=plant_options_from_args(args))
        asyncio.run(_run(cfg))
    except MissingExtraError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 4
    except (ValueError, OSError) as exc:
        text = str(exc)  # a message that names its option already (--change ...) is left as it is
        parser.error(text if text.startswith("--") else name_options(text, _OPTIONS))
    except KeyboardInterrupt:
        pass
    return 0
