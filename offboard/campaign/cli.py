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
import sys
from pathlib import Path
from typing import Any

from ._designs import CONTROLLERS, DEFAULT_CONTROLLERS, ONLINE
from ._executors import DASK_CONNECT_TIMEOUT_S, check_scheduler, default_workers, executor, missing_dask_hint
from ._family import load_family
from ._output import plot_campaign, to_json, to_text, write_csv
from ._run import run_campaign

__all__ = ["DASK_CONNECT_TIMEOUT_S", "EXIT_CODES", "add_parser", "run"]

#: What the exit codes of ``offboard campaign`` mean (its ``--help`` prints it).
EXIT_CODES = ("Exit codes: 0 the campaign ran (whatever its flights did: aborted flights are results, "
              "not errors); 2 bad input (one line on stderr); 4 a missing optional extra (cluster for "
              "--dask, lmi for the lmi controller, plot for --plot, sim for --plant multirotor) or no Dask "
              f"scheduler at --dask (it must accept a connection within {DASK_CONNECT_TIMEOUT_S:g} s; one "
              "line on stderr); 130 interrupted by Ctrl-C.")


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``campaign`` on the ``offboard`` subparsers ``sub``; returns its parser."""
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
    p.add_argument("--controllers", default=",".join(DEFAULT_CONTROLLERS),
                   help=f"comma-separated, from {','.join(CONTROLLERS)} (default "
                   f"{','.join(DEFAULT_CONTROLLERS)}: all but {ONLINE}, the online regulator, whose "
                   "flights each make about twenty designs)")
    p.add_argument("--family", type=Path, metavar="FILE", help="family file (JSON or TOML)")
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    p.add_argument("--vertex-cap", type=int, default=None, metavar="V",
                   help="largest number of vertices of the identified polytope (multirotor plant; an outer "
                   "approximation keeps any number of estimates covered; default the family's "
                   "identify_max_vertices, 32)")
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


def run(args: argparse.Namespace) -> int:
    """Run the campaign described by the parsed ``args``; returns the exit code (raises on bad input)."""
    from rrlqr.validation import MissingExtraError

    controllers = _check(args)
    if args.dask is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise MissingExtraError(missing_dask_hint()) from None
        check_scheduler(args.dask)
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
    where = f"dask {args.dask}" if args.dask is not None else \
        f"{workers} local worker{'s' if workers > 1 else ''}"
    if args.plant == "multirotor":
        try:
            import rotorpy  # noqa: F401 - the 'sim' extra, checked before anything is flown
        except ImportError:
            raise MissingExtraError("--plant multirotor needs rotorpy: install the 'sim' extra "
                                    "(pip install 'rrlqr[sim]')") from None

    def designed(name: str) -> None:
        if not args.quiet:
            print(f"offboard campaign: gain {name} designed", file=sys.stderr)

    def left_out(name: str, why: str) -> None:
        print(f"offboard campaign: {name} left out (not flown): {why}", file=sys.stderr)

    execute = executor(workers=workers, dask=args.dask, progress_bar=None if args.quiet else progress_bar)
    result, specs = run_campaign(family, controllers, plant=args.plant, flights=args.flights,
                                 design_fraction=args.design_fraction, seed=args.seed, execute=execute,
                                 executor=where, designed=designed, left_out=left_out)
    if args.csv is not None:
        write_csv(result, args.csv)
    if args.plot is not None:
        plot_campaign(result, specs, args.plot)
    if args.format == "json":
        sys.stdout.write(json.dumps(to_json(result)) + "\n")
    else:
        sys.stdout.write(to_text(result))
    return 0
