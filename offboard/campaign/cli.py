"""``offboard campaign``: fly a vehicle family with several controllers and compare them.

Exit codes (:data:`EXIT_CODES`, also in ``offboard campaign --help``): 0 the campaign ran (whatever its
flights did: outcomes are results); 2 bad input (one line on stderr); 4 a missing optional extra
(``cluster`` for ``--dask``, ``lmi`` for the ``lmi`` controller, ``plot`` for ``--plot``, ``sim`` for
``--plant multirotor``) or no Dask scheduler at the address: it must accept a connection within
:data:`DASK_CONNECT_TIMEOUT_S`, checked before anything is designed or flown; 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import time
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from ..transports._transport import LinkError
from ._campaign import (
    CONTROLLERS,
    CampaignResult,
    design_gains,
    identify_family,
    load_family,
    make_excite_specs,
    make_specs,
    plot_campaign,
    run_dask,
    run_excite,
    run_flight,
    run_local,
    to_json,
    to_text,
    write_csv,
)

__all__ = ["DASK_CONNECT_TIMEOUT_S", "EXIT_CODES", "add_parser", "run"]

#: How long the Dask scheduler of ``--dask`` gets to accept a connection (and Dask's client to connect), s.
DASK_CONNECT_TIMEOUT_S = 5.0
#: Dask's default scheduler port, for an address that gives none.
_DASK_PORT = 8786
#: What the exit codes of ``offboard campaign`` mean (its ``--help`` prints it).
EXIT_CODES = ("Exit codes: 0 the campaign ran (whatever its flights did: aborted flights are results, "
              "not errors); 2 bad input (one line on stderr); 4 a missing optional extra (cluster for "
              "--dask, lmi for the lmi controller, plot for --plot, sim for --plant multirotor) or no Dask "
              f"scheduler at --dask (it must accept a connection within {DASK_CONNECT_TIMEOUT_S:g} s; one "
              "line on stderr); 130 interrupted by Ctrl-C.")


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``campaign`` on the ``offboard`` subparsers ``sub``; returns its parser."""
    from ._campaign import default_workers

    p = sub.add_parser(
        "campaign", help="fly a vehicle family with several controllers and compare them",
        description="Fly the figure-8 on every held-out vehicle of a family with every controller (the same "
        "Flight code as 'offboard fly', on a simulated clock and link) and print per-controller median, 95th "
        "percentile and worst case of the tracking metrics.", epilog=EXIT_CODES)
    p.add_argument("--plant", choices=("linear", "multirotor"), default="linear",
                   help="linear: the mock flies the uncertain model (true polytope known); multirotor: the "
                   "nonlinear rigid body (default linear)")
    p.add_argument("--flights", type=int, default=40, help="vehicles in the family (default 40)")
    p.add_argument("--design-fraction", type=float, default=0.1,
                   help="share of the vehicles used to design the gains (flown and identified on the "
                   "multirotor plant); the rest is held out and scored (default 0.1)")
    p.add_argument("--controllers", default=",".join(CONTROLLERS),
                   help=f"comma-separated, from {','.join(CONTROLLERS)} (default all)")
    p.add_argument("--family", type=Path, metavar="FILE", help="family file (JSON or TOML)")
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    p.add_argument("--vertex-cap", type=int, default=None, metavar="V",
                   help="largest number of vertices of the identified polytope (multirotor plant; an outer "
                   "approximation keeps any number of estimates covered; default the family's "
                   "identify_max_vertices, 16)")
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--workers", type=int, default=None,
                    help=f"local worker processes (default the number of cores, here {default_workers()})")
    ex.add_argument("--dask", metavar="ADDRESS", help="Dask scheduler, e.g. tcp://SCHEDULER:8786")
    p.add_argument("--no-tune", action="store_true", help="design every gain with the family's settings "
                   "(mu_closed, mu_block, beta) and the model's weights instead of each controller's own "
                   "tuned knobs (default: tuned)")
    p.add_argument("--format", choices=("text", "json"), default="text",
                   help="text: one row per controller, then the checks; json: settings, gains, summary "
                   "and every flight as one object")
    p.add_argument("--csv", type=Path, metavar="FILE", help="every flight, one row")
    p.add_argument("--plot", type=Path, metavar="DIR", help="RMS distribution and the worst flight of each")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--verbose", action="store_true", help="log everything (debug)")
    p.set_defaults(run_sync=run)
    return p


def _controllers(text: str) -> list[str]:
    names = [c.strip() for c in text.split(",") if c.strip()]
    if not names:
        raise ValueError("--controllers needs at least one controller")
    for c in names:
        if c not in CONTROLLERS:
            raise ValueError(f"unknown controller {c!r}; choose from {', '.join(CONTROLLERS)}")
    if len(set(names)) != len(names):
        raise ValueError("--controllers names a controller twice")
    return names


def _check(args: argparse.Namespace) -> list[str]:
    if args.flights < 1:
        raise ValueError(f"--flights must be >= 1, got {args.flights}")
    if not 0.0 <= args.design_fraction < 1.0:
        raise ValueError(f"--design-fraction must be in [0, 1), got {args.design_fraction}")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    if args.vertex_cap is not None and args.vertex_cap < 5:
        raise ValueError(f"--vertex-cap must be >= 5 (a region of 4 coefficients per second-order axis), got "
                         f"{args.vertex_cap}")
    if round(args.design_fraction * args.flights) >= args.flights:
        raise ValueError("--design-fraction leaves no held-out vehicle to score")
    if args.plant == "multirotor" and round(args.design_fraction * args.flights) < 1:
        raise ValueError("--plant multirotor identifies its gains from the design share: --design-fraction "
                         "must leave at least one design vehicle")
    return _controllers(args.controllers)


def _check_scheduler(address: str, timeout_s: float = DASK_CONNECT_TIMEOUT_S) -> None:
    """Fail fast on ``--dask``: the scheduler at ``address`` must accept a TCP connection in ``timeout_s``.

    ``tcp://HOST:PORT``, ``tls://HOST:PORT`` or ``HOST:PORT`` (port 8786 when left out) are tried; other
    Dask transports are left to Dask's own connect, bounded by the same timeout (s).

    Raises
    ------
    ValueError
        An address without a host or with a bad port (exit 2).
    LinkError
        Nothing accepts the connection in time (exit 4; the line says why).
    """
    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    if parts.scheme not in ("tcp", "tls"):
        return
    try:
        host, port = parts.hostname, parts.port or _DASK_PORT
    except ValueError as exc:
        raise ValueError(f"bad --dask address {address!r}: {exc}") from None
    if not host:
        raise ValueError(f"bad --dask address {address!r}: no host (e.g. tcp://SCHEDULER:{_DASK_PORT})")
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        why = exc.strerror or str(exc) or type(exc).__name__
        raise LinkError(f"no Dask scheduler at {address}: {why} (connecting for at most {timeout_s:g} s)"
                        ) from None


def run(args: argparse.Namespace) -> int:
    """Run the campaign described by the parsed ``args``; returns the exit code (raises on bad input)."""
    from rrlqr.validation import MissingExtraError

    from ._campaign import default_workers

    controllers = _check(args)
    if args.dask is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            from ._campaign import missing_dask_hint

            raise MissingExtraError(missing_dask_hint()) from None
        _check_scheduler(args.dask)
    if args.plot is not None:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise MissingExtraError("plotting needs matplotlib: install the 'plot' extra "
                                    "(pip install 'rrlqr[plot]')") from None
    family = load_family(args.family)
    overrides: dict[str, Any] = {}
    if args.vertex_cap is not None:
        overrides["identify_max_vertices"] = args.vertex_cap
    if args.no_tune:
        overrides["tune"] = False
    if overrides:
        import dataclasses

        family = dataclasses.replace(family, **overrides)
    from rrlqr.cli import progress_bar

    workers = args.workers or default_workers()
    executor = f"dask {args.dask}" if args.dask is not None else \
        f"{workers} local worker{'s' if workers > 1 else ''}"

    def execute(specs: list[Any], task: Any, what: str) -> list[Any]:
        bar = None if args.quiet else progress_bar(len(specs), what)

        def progress(rec: Any) -> None:
            if bar is not None:
                bar.update(1)

        try:
            if args.dask is not None:
                try:
                    return run_dask(specs, address=args.dask, progress=progress, task=task,
                                    timeout_s=DASK_CONNECT_TIMEOUT_S)
                except OSError as exc:
                    raise LinkError(f"no Dask scheduler at {args.dask}: {exc}") from None
            return run_local(specs, workers=workers, progress=progress, task=task)
        finally:
            if bar is not None:
                bar.close()

    t0 = time.perf_counter()
    design_flights: list[Any] = []
    identification = None
    design_vehicle = None
    if args.plant == "multirotor":
        try:
            import rotorpy  # noqa: F401 - the 'sim' extra, checked before anything is flown
        except ImportError:
            raise MissingExtraError("--plant multirotor needs rotorpy: install the 'sim' extra "
                                    "(pip install 'rrlqr[sim]')") from None
        excite = make_excite_specs(family, flights=args.flights, design_fraction=args.design_fraction,
                                   seed=args.seed, plant=args.plant)
        design_flights = execute(excite, run_excite, "design flights")
        design_vehicle, identification = identify_family(design_flights, family)
    def designed(name: str) -> None:
        if not args.quiet:
            print(f"offboard campaign: gain {name} designed", file=sys.stderr)

    gains = design_gains(family, controllers, design_vehicle, progress=designed)
    for name, why in gains.left_out.items():
        print(f"offboard campaign: {name} left out (not flown): {why}", file=sys.stderr)
    controllers = [c for c in controllers if c not in gains.left_out]
    if not controllers:
        raise ValueError("no controller left to fly: every design failed (see above)")
    specs, n_design = make_specs(family, gains, controllers, flights=args.flights,
                                 design_fraction=args.design_fraction, seed=args.seed, plant=args.plant,
                                 design_vehicle=design_vehicle)
    records = execute(specs, run_flight, "flights")
    result = CampaignResult(args.plant, args.seed, args.flights, n_design, controllers, family, gains,
                            records, time.perf_counter() - t0, executor, design_flights, identification)
    if args.csv is not None:
        write_csv(result, args.csv)
    if args.plot is not None:
        plot_campaign(result, specs, args.plot)
    if args.format == "json":
        sys.stdout.write(json.dumps(to_json(result)) + "\n")
    else:
        sys.stdout.write(to_text(result))
    return 0
