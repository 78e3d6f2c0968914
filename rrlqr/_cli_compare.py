"""``rrlqr compare``: the regulator against the nominal LQR and LMI designs, as in Section V of the paper.

For every method (both regulator forms with the paper's settings, the nominal LQR, quadratic stabilization,
the extended LMI and the extended H-infinity design) one row:

* ``rho_bar``: the largest rho such that, for every ``rho' <= rho``, the gain designed for the vertices
  ``(rho' F_i, G_i)`` keeps the closed loop Schur stable at every *frozen* point of that polytope (spectral
  radius over the vertices and a simplex sampling);
* ``rho_bar_tv``: the same search with the quadratic-stability certificate as the test (stability for
  *time-varying* alpha_k);
* the median wall-clock time of one design of the unscaled model (cold: problem set-up included);
* as in the paper's Figs. 1-2, the largest closed-loop ``|eigenvalue|`` of the gain designed at the method's
  own ``rho_bar``, over the polytopes of the comparison points ``--at``.

Every search shares :func:`rrlqr._stability.robustness_margin` (scan, then bisection of the first unstable
interval); the scan steps and tolerances are printed with the table.

H-infinity performance channels (the paper does not print the one of its reference [26]); ``s`` normalizes
the weights, ``s = sqrt(max(lambda_max(Q), lambda_max(R)))``:

* ``cost``: ``w`` enters every state (``Bw = I_n``), ``z = [Q^1/2 x; R^1/2 u] / s`` (the LQR cost's own
  weights; on Example 2 this leaves the input almost unweighted, as the regulator's weights do);
* ``state``: ``Bw = I_n``, ``z = x``;
* ``input``: ``w`` enters with the input (``Bw = G0``), ``z`` as in ``cost``.

``--hinf-gamma`` takes ``min`` (gamma minimized at each rho, capped at ``--gamma-max``), a number (a fixed
bound) or ``Nx`` (N times the minimal gamma of the nominal model, rho = 0).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import examples as _examples
from ._model import PolytopicModel, Weights
from ._riccati import ConvergenceError, design
from ._stability import polytope_eigenvalues, robustness_margin, spectral_radius

__all__ = ["PAPER", "Method", "compare", "default_methods", "hinf_channel", "register", "run"]

#: The paper's numbers (Section V) for the built-in examples.
PAPER: dict[str, dict[str, Any]] = {
    "paper1": {
        "rho_bar": {"regulator": 1.9130, "ref26": 1.0511},
        "max_abs_eig": {"regulator": {"1.0511": 0.937381, "1.913": 0.999980},
                        "ref26": {"1.0511": 0.999707, "1.913": 1.296115}},
        "design_time_ms": {"regulator": 1.7, "ref26": 149.7},
    },
    "quadrotor": {"rho_bar": {"regulator": 11.5002, "ref26": 11.4967}},
}

_AT_DEFAULT = {"paper1": (1.0511, 1.9130), "quadrotor": (11.4967, 11.5002)}
#: (rho_max, regulator scan step, regulator tol, LMI scan step, LMI tol) per example.
_SCAN_DEFAULT = {"paper1": (4.0, 0.05, 1e-5, 0.05, 1e-4), "quadrotor": (40.0, 0.05, 1e-5, 0.25, 1e-3)}
_SCAN_FILE = (20.0, 0.05, 1e-5, 0.1, 1e-3)
_CHANNELS = ("cost", "state", "input")


def hinf_channel(name: str, model: PolytopicModel, weights: Weights) -> dict[str, np.ndarray]:
    """``Bw (n, q)``, ``Cz (p, n)``, ``Dz (p, m)`` of the named channel (module notes)."""
    n, m = model.n, model.m
    if name not in _CHANNELS:
        raise ValueError(f"H-infinity channel must be one of {', '.join(_CHANNELS)}, got {name!r}")
    if name == "state":
        return {"Bw": np.eye(n), "Cz": np.eye(n), "Dz": np.zeros((n, m))}
    Q, R = np.asarray(weights.Q), np.asarray(weights.R)
    s = float(np.sqrt(max(np.linalg.eigvalsh(Q).max(), np.linalg.eigvalsh(R).max())))
    Qh = np.linalg.cholesky(Q).T / s
    Rh = np.linalg.cholesky(R).T / s
    Cz = np.vstack([Qh, np.zeros((m, n))])
    Dz = np.vstack([np.zeros((n, m)), Rh])
    return {"Bw": np.eye(n) if name == "cost" else np.array(model.G0), "Cz": Cz, "Dz": Dz}


@dataclass(eq=False)
class Method:
    """One row of the comparison.

    ``warm(rho)`` designs for the vertices ``(rho F_i, G_i)`` (``None`` on failure) and is what the margin
    searches call; ``cold(model)`` is one complete design from scratch, timed for the table; ``lmi`` selects
    the coarser LMI scan.
    """

    name: str
    settings: str
    warm: Callable[[float], np.ndarray | None]
    cold: Callable[[PolytopicModel], Any]
    lmi: bool
    info: dict[str, Any] = field(default_factory=dict)


def _regulator(model: PolytopicModel, weights: Weights, form: str, mu: float, beta: float | None,
               method: str) -> Method:
    b = beta if form == "block" else None

    def warm(rho: float) -> np.ndarray:
        return design(model.scaled(rho), weights, form=form, mu=mu, beta=b, method=method).K  # type: ignore

    def cold(m: PolytopicModel) -> Any:
        return design(m, weights, form=form, mu=mu, beta=b, method=method)  # type: ignore[arg-type]

    settings = f"{form} form, mu={mu:g}" + (f", beta={beta:g}" if form == "block" else "") + f", {method}"
    return Method(f"regulator ({form})", settings, warm, cold, False)


def _gamma_value(spec: str, model: PolytopicModel,
                 channel: dict[str, np.ndarray]) -> tuple[float | None, str]:
    from ._baselines import hinf_extended

    if spec == "min":
        return None, "gamma minimized"
    if spec.endswith("x"):
        try:
            factor = float(spec[:-1])
        except ValueError:
            raise ValueError(f"--hinf-gamma must be 'min', a number or 'Nx', got {spec!r}") from None
        if not factor > 1.0:
            raise ValueError(f"--hinf-gamma {spec!r}: the factor must be > 1")
        nominal = hinf_extended(model.scaled(0.0), **channel)
        if nominal.gamma is None:
            raise ValueError(f"--hinf-gamma {spec!r}: the nominal H-infinity problem is {nominal.status}")
        g = factor * nominal.gamma
        return g, f"gamma = {factor:g} x nominal minimum {nominal.gamma:.4g} = {g:.4g}"
    try:
        g = float(spec)
    except ValueError:
        raise ValueError(f"--hinf-gamma must be 'min', a number or 'Nx', got {spec!r}") from None
    if not (np.isfinite(g) and g > 0):
        raise ValueError(f"--hinf-gamma must be > 0, got {spec!r}")
    return g, f"gamma = {g:g}"


def _baseline(kind: str, model: PolytopicModel, *, eps: float, hinf: dict[str, Any] | None = None,
              name: str | None = None, settings: str = "") -> Method:
    from . import _baselines as bl

    opts = dict(hinf or {})
    d = bl.designer(kind, model, eps=eps, **opts)  # type: ignore[arg-type]
    last: dict[str, Any] = {}

    def warm(rho: float) -> np.ndarray | None:
        r = d(rho)
        last["status"], last["gamma"] = r.status, r.gamma
        return r.K

    def cold(m: PolytopicModel) -> Any:
        if kind == "quadratic":
            return bl.quadratic_stabilization(m, eps=eps)
        if kind == "extended":
            return bl.extended_lmi(m, eps=eps)
        return bl.hinf_extended(m, eps=eps, **opts)

    return Method(name or kind, settings, warm, cold, True, {"last": last})


def _fixed(name: str, K: np.ndarray, settings: str) -> Method:
    K = np.array(K, dtype=float)
    return Method(name, settings, lambda rho: K, lambda m: K, False)


def default_methods(model: PolytopicModel, weights: Weights, *,
                    regulators: list[tuple[str, float, float | None]],
                    reg_method: str = "dare", channels: tuple[str, ...] = ("cost",),
                    gammas: tuple[str, ...] = ("min",), gamma_max: float = 1e4, eps: float = 1e-9,
                    extra: list[Method] | None = None) -> list[Method]:
    """The rows of the comparison: regulators ``(form, mu, beta)``, the LQR, and the LMI baselines."""
    from . import _baselines as bl

    rows = [_regulator(model, weights, f, mu, beta, reg_method) for f, mu, beta in regulators]

    def lqr_warm(rho: float) -> np.ndarray | None:
        return bl.lqr_nominal(model, weights).K

    rows.append(Method("nominal LQR", "DARE of (F0, G0, Q, R)", lqr_warm,
                       lambda m: bl.lqr_nominal(m, weights), False))
    rows.append(_baseline("quadratic", model, eps=eps, name="quadratic stabilization",
                          settings="common X, K = Y X^-1"))
    rows.append(_baseline("extended", model, eps=eps, name="extended LMI",
                          settings="vertex P_i, common G, K = W G^-1"))
    for ch in channels:
        chan = hinf_channel(ch, model, weights)
        for spec in gammas:
            g, text = _gamma_value(spec, model, chan)
            cap = f" (cap {gamma_max:g})" if g is None else ""
            rows.append(_baseline("hinf", model, eps=eps, hinf={**chan, "gamma": g, "gamma_max": gamma_max},
                                  name=f"H-inf extended [{ch}, {spec}]",
                                  settings=f"channel {ch}, {text}{cap}"))
    rows.extend(extra or [])
    return rows


def median_ms(fn: Callable[[], Any], repeat: int) -> float:
    """Median wall-clock time of ``fn()`` over ``repeat`` calls, ms."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def compare(model: PolytopicModel, methods: list[Method], *, at: tuple[float, ...], rho_max: float,
            reg_step: float, reg_tol: float, lmi_step: float, lmi_tol: float, points: int = 201,
            at_points: int = 2001, repeat: int = 5, time_varying: bool = True,
            progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Run the comparison; one dict per method (the JSON rows of ``rrlqr compare``).

    Parameters
    ----------
    model : PolytopicModel
        Unscaled vertices ``(F_i, G_i)``.
    methods : list of Method
    at : tuple of float
        Comparison points: the gain designed at each method's ``rho_bar`` is evaluated over these polytopes.
    rho_max, reg_step, reg_tol, lmi_step, lmi_tol : float
        Scan limit, scan steps and bisection tolerances on rho (LMI rows and every certificate search use the
        ``lmi_*`` pair: each of their evaluations is an SDP solve).
    points, at_points : int
        Simplex sampling for the margins and for the comparison points.
    repeat : int
        Designs timed per method (median reported).
    time_varying : bool
        Also run the quadratic-certificate margin search.
    progress : callable, optional
        Called with a short label after each stage.
    """
    from . import _baselines as bl

    cert = bl.certifier(model.n, model.V)

    def tv_measure(scaled: PolytopicModel, K: np.ndarray) -> float:
        return cert(scaled.vertex_closed_loops(K)).rate_bound

    rows = []
    for meth in methods:
        step, tol = (lmi_step, lmi_tol) if meth.lmi else (reg_step, reg_tol)
        t0 = time.perf_counter()
        ti = robustness_margin(model, design_fn=meth.warm, rho_max=rho_max, rho_step=step, tol=tol,
                               points=points)
        ti_s = time.perf_counter() - t0
        if progress:
            progress(f"{meth.name}: rho_bar")
        row: dict[str, Any] = {"method": meth.name, "settings": meth.settings,
                               "rho_bar": ti.rho_bar, "rho_unstable": ti.rho_unstable,
                               "radius_at_rho_bar": ti.radius, "scan": {"step": step, "tol": tol,
                                                                         "rho_max": rho_max},
                               "evaluations": ti.evaluations, "search_time_s": ti_s}
        if time_varying:
            tv = robustness_margin(model, design_fn=meth.warm, stability=tv_measure, rho_max=rho_max,
                                   rho_step=lmi_step, tol=lmi_tol)
            row["rho_bar_tv"] = tv.rho_bar
            row["rho_unstable_tv"] = tv.rho_unstable
            row["rate_bound_at_rho_bar_tv"] = tv.radius
            if progress:
                progress(f"{meth.name}: rho_bar (time-varying)")
        try:
            result = meth.cold(model)
        except ConvergenceError as exc:
            result = exc
        status = getattr(result, "status", "optimal" if not isinstance(result, Exception) else "failed")
        row["status_at_rho_1"] = status
        if getattr(result, "gamma", None) is not None:
            row["gamma_at_rho_1"] = float(result.gamma)
        row["design_time_ms"] = median_ms(lambda m=meth: _safe(m.cold, model), repeat)
        if meth.lmi:
            row["design_time_warm_ms"] = median_ms(lambda m=meth: m.warm(1.0), repeat)
        if progress:
            progress(f"{meth.name}: timing")
        K = ti.K
        row["K_at_rho_bar"] = None if K is None else np.asarray(K).tolist()
        row["max_abs_eig_at"] = {f"{a:g}": (None if K is None else spectral_radius(model.scaled(a), K,
                                                                                    points=at_points))
                                 for a in at}
        rows.append(row)
    return rows


def _safe(fn: Callable[[PolytopicModel], Any], model: PolytopicModel) -> Any:
    try:
        return fn(model)
    except ConvergenceError as exc:
        return exc


# ---------------------------------------------------------------------------------------------------------
# Command line.
# ---------------------------------------------------------------------------------------------------------
def register(subparsers: Any) -> None:
    """Add the ``compare`` sub-command to an ``argparse`` sub-parser collection."""
    p = subparsers.add_parser("compare",
                              help="regulator vs nominal LQR and LMI designs: margins, certificates, time",
                              description=__doc__.splitlines()[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--example", choices=sorted(_examples.EXAMPLES), help="built-in example")
    src.add_argument("--model", metavar="FILE", help="model file (JSON or TOML)")
    p.add_argument("--format", choices=("text", "json"), default="text", help="output format")
    p.add_argument("--plot", metavar="FILE",
                   help="closed-loop eigenvalue clouds at the --at points (PNG, PDF)")
    p.add_argument("--at", type=float, nargs="+", metavar="RHO",
                   help="comparison points (default: paper1 1.0511 1.9130; quadrotor 11.4967 11.5002)")
    p.add_argument("--hinf-channel", nargs="+", choices=_CHANNELS, default=["cost"],
                   help="H-infinity performance channel(s) (default: cost)")
    p.add_argument("--hinf-gamma", nargs="+", default=["min"], metavar="GAMMA",
                   help="'min', a number, or 'Nx' (N times the nominal minimum); one row each (default: min)")
    p.add_argument("--gamma-max", type=float, default=1e4, help="cap on the minimized gamma (default 1e4)")
    p.add_argument("--method", choices=("dare", "iterate"), default="dare",
                   help="regulator solver (default dare)")
    p.add_argument("--rho-max", type=float, help="largest rho scanned")
    p.add_argument("--rho-step", type=float, help="scan step for the regulator and LQR rows")
    p.add_argument("--tol", type=float, help="bisection tolerance for the regulator and LQR rows")
    p.add_argument("--lmi-step", type=float, help="scan step for LMI rows and certificate searches")
    p.add_argument("--lmi-tol", type=float, help="bisection tolerance for LMI rows and certificate searches")
    p.add_argument("--lmi-eps", type=float, default=1e-9, help="LMI strictness margin (default 1e-9)")
    p.add_argument("--repeat", type=int, default=5, help="designs timed per method (median; default 5)")
    p.add_argument("--no-time-varying", action="store_true", help="skip the quadratic-certificate searches")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run)


def _positive(name: str, value: float | None, default: float) -> float:
    if value is None:
        return default
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be > 0, got {value}")
    return float(value)


def run(args: argparse.Namespace) -> int:
    """Run ``rrlqr compare``; returns the exit code. Bad input raises ``ValueError`` (one-line message)."""
    if args.example:
        ex = _examples.get(args.example)
        model, weights, key = ex.model, ex.weights, ex.name
        if ex.form == "block":
            regs = [("block", ex.mu, ex.beta), ("closed", ex.mu, None)]
        else:
            regs = [("closed", ex.mu, None), ("block", ex.mu, 1.2)]
        scan = _SCAN_DEFAULT[key]
        at = tuple(args.at) if args.at else _AT_DEFAULT[key]
    else:
        from ._io import load_model_file

        mf = load_model_file(args.model)
        model, weights, key = mf.model, mf.weights, mf.model.name
        mu = mf.mu if mf.mu is not None else 1e10
        beta = mf.beta if mf.beta is not None else 1.2
        regs = [("closed", mu, None), ("block", mu, beta)]
        if mf.form == "block":
            regs.reverse()
        scan = _SCAN_FILE
        at = tuple(args.at) if args.at else (1.0,)
    rho_max = _positive("--rho-max", args.rho_max, scan[0])
    reg_step = _positive("--rho-step", args.rho_step, scan[1])
    reg_tol = _positive("--tol", args.tol, scan[2])
    lmi_step = _positive("--lmi-step", args.lmi_step, scan[3])
    lmi_tol = _positive("--lmi-tol", args.lmi_tol, scan[4])
    eps = _positive("--lmi-eps", args.lmi_eps, 1e-9)
    gamma_max = _positive("--gamma-max", args.gamma_max, 1e4)
    if args.repeat < 1:
        raise ValueError(f"--repeat must be >= 1, got {args.repeat}")
    if any(not (np.isfinite(a) and a >= 0) for a in at):
        raise ValueError("--at values must be finite and >= 0")
    extra = []
    if key == "quadrotor":
        printed = "fixed gain printed in the paper"
        extra = [_fixed("paper K_ref[26] (printed)", _examples.K_REF26_QUADROTOR, printed),
                 _fixed("paper K (printed)", _examples.K_PAPER_QUADROTOR, printed)]
    methods = default_methods(model, weights, regulators=regs, reg_method=args.method,
                              channels=tuple(args.hinf_channel), gammas=tuple(args.hinf_gamma),
                              gamma_max=gamma_max, eps=eps, extra=extra)
    stages = len(methods) * (3 if not args.no_time_varying else 2)
    from tqdm import tqdm

    with tqdm(total=stages, file=sys.stderr, disable=args.no_progress, desc="compare", leave=False) as bar:
        def tick(label: str) -> None:
            bar.set_postfix_str(label[:40])
            bar.update(1)

        rows = compare(model, methods, at=at, rho_max=rho_max, reg_step=reg_step, reg_tol=reg_tol,
                       lmi_step=lmi_step, lmi_tol=lmi_tol, repeat=args.repeat,
                       time_varying=not args.no_time_varying, progress=tick)
    out = {"example": key, "n": model.n, "m": model.m, "V": model.V, "at": list(at),
           "lmi_eps": eps, "rows": rows, "paper": PAPER.get(key)}
    if args.plot:
        _plot(args.plot, model, rows, at)
    if args.format == "json":
        print(json.dumps(out, indent=1, default=_json_default))
    else:
        print(format_table(out))
    return 0


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")


def _f(x: Any, digits: int = 4) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not np.isfinite(x):
        return "inf" if x > 0 else "nan"
    return f"{x:.{digits}f}"


def format_table(out: dict[str, Any]) -> str:
    """The text table of ``rrlqr compare`` (from the JSON object)."""
    at = out["at"]
    head = ["method", "rho_bar", "rho_bar_tv", "time ms", *[f"|eig| @{a:g}" for a in at], "settings"]
    lines = []
    for r in out["rows"]:
        rho_tv = r.get("rho_bar_tv")
        cells = [r["method"], _f(r["rho_bar"]), _f(rho_tv), f"{r['design_time_ms']:.2f}",
                 *[_f(r["max_abs_eig_at"][f"{a:g}"], 6) for a in at], r["settings"]]
        lines.append(cells)
    widths = [max(len(str(c)) for c in col) for col in zip(head, *lines, strict=True)]
    fmt = "  ".join(f"{{:<{w}}}" if i in (0, len(head) - 1) else f"{{:>{w}}}" for i, w in enumerate(widths))
    text = [f"compare: {out['example']} (n={out['n']}, m={out['m']}, V={out['V']})", fmt.format(*head),
            "  ".join("-" * w for w in widths)]
    text += [fmt.format(*c) for c in lines]
    scans = sorted({(r["scan"]["step"], r["scan"]["tol"]) for r in out["rows"]})
    text.append("")
    text.append("rho_bar: frozen alpha (spectral radius); rho_bar_tv: time-varying alpha (quadratic "
                "certificate); time: median cold design of the unscaled model.")
    text.append("scan step/tol: " + ", ".join(f"{s:g}/{t:g}" for s, t in scans)
                + f"; LMI strictness eps = {out['lmi_eps']:g}")
    paper = out.get("paper")
    if paper:
        text.append("paper: rho_bar regulator " + f"{paper['rho_bar']['regulator']:g}, [26] "
                    f"{paper['rho_bar']['ref26']:g}")
        if "max_abs_eig" in paper:
            eig = paper["max_abs_eig"]
            reg = ", ".join(f"@{k} {v:g}" for k, v in eig["regulator"].items())
            ref = ", ".join(f"@{k} {v:g}" for k, v in eig["ref26"].items())
            text.append(f"paper: max|eig| regulator {reg}; [26] {ref}")
        if "design_time_ms" in paper:
            text.append(f"paper: design time regulator {paper['design_time_ms']['regulator']:g} ms, "
                        f"[26] {paper['design_time_ms']['ref26']:g} ms")
    return "\n".join(text)


def _plot(path: str, model: PolytopicModel, rows: list[dict[str, Any]], at: tuple[float, ...]) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ValueError("--plot needs matplotlib (install the 'plot' extra)") from None
    fig, axes = plt.subplots(1, len(at), figsize=(5.0 * len(at), 5.0), squeeze=False)
    theta = np.linspace(0.0, 2.0 * np.pi, 400)
    markers = "o^sDv<>xP*h"
    for ax, a in zip(axes[0], at, strict=True):
        ax.plot(np.cos(theta), np.sin(theta), "k-", lw=0.8)
        scaled = model.scaled(a)
        for i, r in enumerate(rows):
            if r["K_at_rho_bar"] is None:
                continue
            ev = polytope_eigenvalues(scaled, np.asarray(r["K_at_rho_bar"]), points=201).ravel()
            ax.plot(ev.real, ev.imag, markers[i % len(markers)], ms=2.5, alpha=0.6,
                    label=f"{r['method']}: {r['max_abs_eig_at'][f'{a:g}']:.4f}")
        ax.set_aspect("equal")
        ax.set_title(f"closed-loop eigenvalues, vertices ({a:g} F_i, G_i)")
        ax.set_xlabel("Re")
        ax.set_ylabel("Im")
        ax.legend(fontsize=6, loc="lower left")
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=150)
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot write plot {path}: {exc}") from None
    finally:
        plt.close(fig)
