"""``rrlqr montecarlo``: the Monte Carlo tracking study of the paper's Table 2 and Figs. 3-5, on Example 2.

Registered into the main command line by :func:`register`; :func:`run` returns the exit code. Bad input
raises ``ValueError`` with a one-line message (the main CLI prints it and exits with code 2).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from trajectories import Figure8, Hover, Trajectory

from ._io import check_gain_for_model, load_gain
from ._model import PolytopicModel
from ._montecarlo import (
    PAPER_TABLE2,
    MonteCarloResult,
    monte_carlo,
    paper_gains,
    paper_trajectory,
    paper_x0,
    reference_states,
)

__all__ = ["register", "run"]

_REGULATOR, _REF26 = "Theorem 1", "[26, Theorem 3]"
_COLUMNS = ("||e_v||_L2", "sigma_v", "||e_p||_L2", "sigma_p", "||u||_L2")


def register(subparsers: Any) -> None:
    """Add the ``montecarlo`` sub-command to an ``argparse`` sub-parsers object."""
    p = subparsers.add_parser(
        "montecarlo", help="Monte Carlo tracking study on the uncertain quadrotor model (Table 2, Figs. 3-5)",
        description="Fly M uncertain closed loops of N steps of the paper's Example 2 for the regulator "
                    "(Theorem 1, designed here), the paper's K_ref[26] and the nominal LQR (plus --gain "
                    "files), and report the metrics of Table 2. Command u = u_ff + K x, x = [e_v; e_p], "
                    "inputs are the model's normalized commands.")
    p.add_argument("--runs", type=int, default=1000, help="number of flights M (default 1000)")
    p.add_argument("--steps", type=int, default=3000, help="steps per flight N, dt = 0.01 s (default 3000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random generator (default 0)")
    p.add_argument("--gain", action="append", default=[], metavar="FILE",
                   help="gain file (rrlqr design --format json) to add as a row; repeatable")
    p.add_argument("--include-printed", action="store_true",
                   help="also fly the paper's printed Theorem 1 gain")
    p.add_argument("--format", choices=("text", "json"), default="text", help="output format (default text)")
    p.add_argument("--plot", metavar="DIR", help="write Figs. 3-5 as PNG files into DIR")
    p.add_argument("--time-invariant", action="store_true",
                   help="draw alpha once per flight instead of at every step")
    p.add_argument("--process-noise", type=float, default=0.0, metavar="STD",
                   help="std of Gaussian noise added to the velocity states each step, m/s (default 0)")
    p.add_argument("--measurement-noise", type=float, default=0.0, metavar="STD",
                   help="std of Gaussian noise on every fed-back state, state units (default 0)")
    p.add_argument("--x0", default="paper",
                   help="initial error [e_v; e_p]: 'paper' (the paper's 7 numbers, a zero inserted at "
                        "--pad-index), 'zero', or 8 comma-separated numbers (write --x0=-0.1,... for a "
                        "leading minus)")
    p.add_argument("--pad-index", type=int, default=7,
                   help="where the paper's x0 gets its missing 8th entry (default 7: the yaw error)")
    p.add_argument("--at-rest", action="store_true",
                   help="the vehicle starts at rest: the velocity part of x0 becomes -v_ref(0)")
    p.add_argument("--trajectory", choices=("figure8", "hover"), default="figure8",
                   help="reference: Gerono's 8 through the origin, or hover (plain regulation)")
    p.add_argument("--amplitude", type=float, default=0.4, metavar="M", help="8's half-length A, m (0.4)")
    p.add_argument("--mean-speed", type=float, default=0.5, metavar="M/S", help="8's mean speed, m/s (0.5)")
    p.add_argument("--ramp", type=float, default=0.0, metavar="S",
                   help="smooth start of the 8 from rest over S seconds (default 0: abrupt start)")
    p.add_argument("--divergence-limit", type=float, default=1e6,
                   help="a flight diverges when some |x_i| exceeds this (default 1e6)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run)


# ---------------------------------------------------------------------------------------------------------
def _parse_x0(text: str, pad_index: int) -> np.ndarray:
    key = text.strip().lower()
    if key == "paper":
        return paper_x0(pad_index=pad_index)
    if key == "zero":
        return np.zeros(8)
    parts = [s for s in key.replace(",", " ").split() if s]
    try:
        vals = [float(s) for s in parts]
    except ValueError:
        raise ValueError(f"--x0 must be 'paper', 'zero' or 8 numbers, got {text!r}") from None
    if len(vals) != 8 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"--x0 must hold 8 finite numbers, got {len(vals)} in {text!r}")
    return np.array(vals)


def _trajectory(args: argparse.Namespace, duration_s: float) -> Trajectory:
    if args.trajectory == "hover":
        return Hover(position_m=(0.0, 0.0, -1.0), duration_s=duration_s)
    if not args.amplitude > 0:
        raise ValueError(f"--amplitude must be > 0, got {args.amplitude}")
    if not args.mean_speed > 0:
        raise ValueError(f"--mean-speed must be > 0, got {args.mean_speed}")
    if not args.ramp >= 0:
        raise ValueError(f"--ramp must be >= 0, got {args.ramp}")
    return paper_trajectory(duration_s=duration_s, amplitude_m=args.amplitude, mean_speed_m_s=args.mean_speed,
                            ramp_s=args.ramp)


def _describe(traj: Trajectory) -> dict[str, Any]:
    if isinstance(traj, Figure8):
        return {"type": "figure8 (Gerono)", "amplitude_x_m": traj.amplitude_x_m,
                "amplitude_y_m": traj.amplitude_y_m, "period_s": traj.period_s, "laps": traj.laps,
                "ramp_s": traj.ramp_duration_s, "altitude_m": traj.altitude_m, "frame": traj.frame,
                "peak_speed_m_s": traj.peak_speed_m_s, "peak_acceleration_m_s2": traj.peak_acceleration_m_s2}
    if isinstance(traj, Hover):
        return {"type": "hover", "position_m": traj.position_m.tolist(), "frame": traj.frame,
                "peak_speed_m_s": 0.0, "peak_acceleration_m_s2": 0.0}
    return {"type": type(traj).__name__}  # pragma: no cover - the CLI builds only the two above


def _gains(args: argparse.Namespace, model: PolytopicModel) -> dict[str, np.ndarray]:
    gains = paper_gains(include_printed=args.include_printed)
    for path in args.gain:
        gf = load_gain(path)
        check_gain_for_model(gf, model, source=f"--gain {path}")
        name = f"file {Path(path).name}"
        if name in gains:
            raise ValueError(f"--gain {path} given twice")
        gains[name] = gf.K
    return gains


def _report(res: MonteCarloResult, traj: Trajectory) -> dict[str, Any]:
    ratios = {f: res.ratio(_REGULATOR, _REF26, f) for f in ("e_v_L2", "e_p_L2", "u_L2")}
    return {
        "runs": res.runs, "steps": res.steps, "dt_s": res.dt, "seed": res.seed,
        "alpha": "time-varying" if res.time_varying else "time-invariant",
        "x0": res.x0.tolist(), "process_noise_std": res.process_noise_std.tolist(),
        "measurement_noise_std": res.measurement_noise_std.tolist(),
        "trajectory": _describe(traj), "reference_deviation_m": res.reference.deviation_m,
        "gains": [g.summary() for g in res.gains],
        "ratio_regulator_over_ref26": ratios,
        "paper_table2": {k: dict(zip(("e_v_L2", "sigma_v", "e_p_L2", "sigma_p", "u_L2"), v, strict=True))
                         for k, v in PAPER_TABLE2.items()},
        "paper_ratio_regulator_over_ref26": {
            "e_v_L2": PAPER_TABLE2[_REGULATOR][0] / PAPER_TABLE2[_REF26][0],
            "e_p_L2": PAPER_TABLE2[_REGULATOR][2] / PAPER_TABLE2[_REF26][2],
            "u_L2": PAPER_TABLE2[_REGULATOR][4] / PAPER_TABLE2[_REF26][4]},
    }


def _text(rep: dict[str, Any]) -> str:
    tr = rep["trajectory"]
    lines = [f"Monte Carlo: {rep['runs']} flights x {rep['steps']} steps of {rep['dt_s']} s, alpha "
             f"{rep['alpha']}, seed {rep['seed']}"]
    if tr["type"].startswith("figure8"):
        lines.append(f"reference: Gerono 8, A = {tr['amplitude_x_m']:g} m, period {tr['period_s']:.4f} s, "
                     f"start ramp {tr['ramp_s']:g} s, peak speed {tr['peak_speed_m_s']:.3f} m/s, "
                     f"peak acceleration {tr['peak_acceleration_m_s2']:.3f} m/s^2")
    else:
        lines.append("reference: hover (plain regulation of the error model)")
    lines.append("x0 = [" + ", ".join(f"{v:g}" for v in rep["x0"]) + "]")
    width = max(24, *(len(g["name"]) + 2 for g in rep["gains"]))
    lines.append(f"{'controller':<{width}}" + "".join(f"{c:>12}" for c in _COLUMNS))
    keys = ("e_v_L2", "sigma_v", "e_p_L2", "sigma_p", "u_L2")
    for g in rep["gains"]:
        if g["diverged"]:
            lines.append(f"{g['name']:<{width}}  DIVERGED: {100 * g['diverged_fraction']:.1f} % of the "
                         f"flights (first at step {g['diverged_at_step']})")
        else:
            lines.append(f"{g['name']:<{width}}" + "".join(f"{g[k]:>12.4f}" for k in keys))
    for name, row in rep["paper_table2"].items():
        lines.append(f"{'paper: ' + name:<{width}}" + "".join(f"{row[k]:>12.4f}" for k in keys))
    r, pr = rep["ratio_regulator_over_ref26"], rep["paper_ratio_regulator_over_ref26"]
    if r["e_p_L2"] is not None:
        lines.append(f"Theorem 1 / [26]: e_p {r['e_p_L2']:.3f} (paper {pr['e_p_L2']:.3f}), "
                     f"e_v {r['e_v_L2']:.3f} (paper {pr['e_v_L2']:.3f}), "
                     f"u {r['u_L2']:.3f} (paper {pr['u_L2']:.3f})")
    return "\n".join(lines)


def _plot(res: MonteCarloResult, directory: str) -> list[str]:
    """Write Figs. 3-5 as PNG files; return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(directory)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create --plot directory {directory}: {exc.strerror or exc}") from None
    ok = [g for g in res.gains if not g.diverged]
    t = res.reference.time_s[:-1]
    ref = res.reference.states
    files = []

    # Fig. 3 seen from above as the flight picture shows it: east to the right, north up.
    fig, ax = plt.subplots(figsize=(6, 5))
    ax.plot(ref[:, 5], ref[:, 4], "k--", lw=1.5, label="reference")
    for g in ok:
        pos = g.first_flight_position_m
        ax.plot(pos[:, 1], pos[:, 0], lw=1, label=f"{g.name} (flight 0)")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title("Trajectory seen from above, north up (Fig. 3)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    files.append(out / "fig3_trajectory.png")

    # Figs. 4-5 on a logarithmic scale: the t = 0 transient (the initial error) would flatten a linear one.
    fig4, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5))
    for g in ok:
        a1.plot(t, g.mean_e_v_norm, lw=1, label=g.name)
        a2.plot(t, g.mean_e_p_norm, lw=1, label=g.name)
    a1.set_ylabel("mean ||e_v||\n(m/s; yaw rate rad/s)")
    a2.set_ylabel("mean ||e_p||\n(m; yaw rad)")
    a2.set_xlabel("time (s)")
    a1.set_title(f"Tracking error norms averaged over {res.runs} flights, log scale (Fig. 4)")
    for a in (a1, a2):
        a.set_yscale("log")
        a.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=8)
    files.append(out / "fig4_error_norms.png")

    fig5, a5 = plt.subplots(figsize=(7, 3.5))
    for g in ok:
        a5.plot(t, g.mean_u_norm, lw=1, label=g.name)
    a5.set_ylabel("mean ||u||\n(normalized command, no unit)")
    a5.set_xlabel("time (s)")
    a5.set_yscale("log")
    a5.grid(True, which="both", alpha=0.3)
    a5.set_title(f"Input norms averaged over {res.runs} flights, log scale (Fig. 5)")
    a5.legend(fontsize=8)
    files.append(out / "fig5_input_norms.png")

    for f, path in zip((fig, fig4, fig5), files, strict=True):
        f.tight_layout()
        f.savefig(path, dpi=120)
        plt.close(f)
    return [str(p) for p in files]


def run(args: argparse.Namespace) -> int:
    """Run the study described by the parsed ``args``; print the report on stdout; return 0.

    Raises
    ------
    ValueError
        Bad options or gain files (one-line message).
    """
    from tqdm import tqdm

    from . import examples

    ex = examples.quadrotor()
    if isinstance(args.steps, bool) or args.steps < 1:
        raise ValueError(f"--steps must be >= 1, got {args.steps}")
    if args.process_noise < 0 or not math.isfinite(args.process_noise):
        raise ValueError(f"--process-noise must be >= 0, got {args.process_noise}")
    if args.measurement_noise < 0 or not math.isfinite(args.measurement_noise):
        raise ValueError(f"--measurement-noise must be >= 0, got {args.measurement_noise}")
    traj = _trajectory(args, args.steps * ex.model.dt)
    x0 = _parse_x0(args.x0, args.pad_index)
    if args.at_rest:
        x0[:4] = 0.0 - reference_states(traj, model=ex.model, steps=1).states[0, :4]
    gains = _gains(args, ex.model)
    w = np.array([args.process_noise] * 4 + [0.0] * 4)
    with tqdm(total=len(gains) * args.steps, unit="step", desc="montecarlo", file=sys.stderr,
              disable=True if args.no_progress else None, leave=False) as bar:
        res = monte_carlo(ex.model, gains, trajectory=traj, x0=x0, runs=args.runs, steps=args.steps,
                          seed=args.seed, time_varying=not args.time_invariant, process_noise_std=w,
                          measurement_noise_std=args.measurement_noise,
                          divergence_limit=args.divergence_limit, progress=bar.update)
    rep = _report(res, traj)
    if args.plot:
        rep["plots"] = _plot(res, args.plot)
    if args.format == "json":
        print(json.dumps(rep, indent=2))
    else:
        print(_text(rep))
        if args.plot:
            print("plots: " + ", ".join(rep["plots"]))
    return 0
