"""Command-line interface ``rrlqr``: design, export, margin, tune, compare, montecarlo.

``design`` prints the gain's margins over the polytope (:meth:`rrlqr.StabilityMargins.describe`) and
records them in the gain file; below the margins ``offboard fly`` requires
(:data:`rrlqr.DEFAULT_REQUIREMENTS`) it warns on stderr, and it warns when the position feedback is much
weaker than the nominal LQR's (:func:`rrlqr.feedback_warnings`) or when a model file's default ``mu`` is
used without tuning.

Exit codes: 0 success; 2 bad input (one line on stderr, no traceback); 3 the design cannot fly: the Riccati
iteration did not converge (the residual reached is printed), the gain is not Schur stable over the
polytope (``design``, the worst point named), the design is not stabilizing even without the vertices
(``margin`` at ``rho_bar = 0``), or no candidate meets the margins (``tune``); 4 an optional dependency is
missing.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import re
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from . import examples, vehicles
from ._cli_output import json_number, jsonable, progress_bar
from ._io import DEFAULT_BETA, DEFAULT_MU, load_gain, load_model_file, model_digest
from ._margins import DEFAULT_REQUIREMENTS, UnsafeGainError, feedback_warnings, stability_margins
from ._model import PolytopicModel, Weights
from ._riccati import ConvergenceError, design, finite_horizon
from ._stability import robustness_margin, spectral_radius
from ._validation import as_positive_scalar
from .validation import MissingExtraError, closest, unknown_choice

__all__ = ["HelpFormatter", "OneLineParser", "Settings", "add_model_arguments", "c_prefix", "check_c_prefix",
           "check_design", "closest_option", "gain_digest", "gain_table", "main", "name_options",
           "progress_bar", "resolve_settings", "warn_margins"]


class HelpFormatter(argparse.HelpFormatter):
    """Help that shows every option's default (and its choices when a metavar hides them).

    Units belong in each option's own help text (``"control rate, Hz"``); the default is appended here, once
    for every parser built on :class:`OneLineParser`, unless the help already states it.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if text == argparse.SUPPRESS:
            return text
        if action.choices is not None and action.metavar is not None:
            text += f" (one of: {', '.join(map(str, action.choices))})"
        hidden = action.default is None or action.default is False or action.default == argparse.SUPPRESS
        shown = not hidden and action.nargs != 0 and action.default != []
        if shown and "default" not in text and action.option_strings:
            text += " (default: %(default)s)"
        return text


_NEGATIVE_NUMBER = re.compile(r"^-\d+$|^-\d*\.\d+(e[-+]?\d+)?$|^-\d+e[-+]?\d+$", re.IGNORECASE)


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser for every command of the project: one-line errors, defaults in the help.

    * Errors are one line on stderr with exit code 2 (no usage dump).
    * Options are never abbreviated (``--lap`` is not ``--laps``), and an unknown option is reported first,
      with the closest known one, before any complaint about missing required options.
    * :class:`HelpFormatter` shows the defaults; sub-parsers made with ``parser_class=OneLineParser`` get the
      same behaviour.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        """Print ``PROG: error: MESSAGE`` as one line on stderr and exit with code 2.

        ``PROG`` is the command's name without its sub-command (``offboard``, not ``offboard fly``): the
        prefix every error of the command has, whether argparse or the command itself finds it.
        """
        self.exit(2, f"{self.prog.split()[0]}: error: {message}\n")

    def _check_value(self, action: argparse.Action, value: Any) -> None:
        """A value outside ``choices`` is refused with the closest choice suggested (a typo of it)."""
        if action.choices is not None and value not in action.choices:
            kind = "command" if isinstance(action, argparse._SubParsersAction) else "value"
            names = [str(c) for c in action.choices]
            raise argparse.ArgumentError(action, str(unknown_choice(kind, str(value), names)))

    def parse_known_args(self, args: Sequence[str] | None = None, namespace: Any = None):  # type: ignore[override]
        """As :meth:`argparse.ArgumentParser.parse_known_args`, after refusing unknown options by name."""
        argv = list(sys.argv[1:] if args is None else args)
        self._refuse_unknown_options(argv)
        return super().parse_known_args(argv, namespace)

    def _refuse_unknown_options(self, argv: list[str]) -> None:
        known = set(self._option_string_actions)
        has_commands = self._subparsers is not None
        for token in argv:
            if token == "--":
                return
            if not token.startswith("-") or token == "-" or _NEGATIVE_NUMBER.match(token):
                if has_commands:
                    return  # what follows belongs to the sub-command's parser
                continue
            name = token.split("=", 1)[0]
            if name in known:
                continue
            guess = closest_option(name, known)
            hint = f" (did you mean {guess}?)" if guess else ""
            self.error(f"unrecognized option {name}{hint}")


def closest_option(name: str, options: Iterable[str]) -> str | None:
    """The long option ``name`` most likely stands for: the one it abbreviates, else the closest spelling.

    Options are never abbreviated on the command line, so a prefix of exactly one option (or of several:
    the closest of them) is what was meant; otherwise :func:`rrlqr.validation.closest` decides.

    Examples
    --------
    >>> closest_option("--alt", ["--altitude", "--rate", "--alpha"])
    '--altitude'
    >>> closest_option("--rat", ["--altitude", "--rate"])
    '--rate'
    >>> closest_option("--xyz", ["--altitude", "--rate"]) is None
    True
    """
    long = [o for o in options if o.startswith("--")]
    prefixed = [o for o in long if o.startswith(name)] if len(name) > 2 else []
    if prefixed:
        return closest(name, prefixed) or min(prefixed, key=len)
    return closest(name, long)


def name_options(message: str, options: Mapping[str, str]) -> str:
    """Say ``message`` in the command line's words: each field name in ``options`` becomes its option.

    The library validates its arguments by their Python names (``rate_hz must be ...``); a command passes
    its table ``{"rate_hz": "--rate", ...}`` so that the user reads the option they typed.

    Examples
    --------
    >>> name_options("rate_hz must be in (0, 250], got 0.0", {"rate_hz": "--rate"})
    '--rate must be in (0, 250], got 0.0'
    """
    for field, option in options.items():
        message = re.sub(rf"(?<![\w-]){re.escape(field)}(?![\w-])", option, message)
    return message


@dataclass(frozen=True)
class Settings:
    """Model, weights and design settings resolved from ``--example``/``--model`` and overrides."""

    model: PolytopicModel
    weights: Weights
    form: str
    mu: float
    beta: float | None
    label: str
    states: tuple[str, ...] = ()
    inputs: tuple[str, ...] = ()


_EXAMPLE_HELP = "; ".join([f"{name}: {fn().description}" for name, fn in examples.EXAMPLES.items()]
                          + [f"{name}: built-in vehicle, {fn().description}"
                             for name, fn in vehicles.VEHICLES.items() if name not in examples.EXAMPLES])


def add_model_arguments(p: argparse.ArgumentParser, *, rho: bool = True) -> None:
    """Add ``--example | --model``, ``--form``, ``--mu``, ``--beta`` (and ``--rho``) to a sub-parser."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--example", metavar="NAME", help=f"built-in example ({_EXAMPLE_HELP})")
    src.add_argument("--model", metavar="FILE", type=Path, help="model file (JSON or TOML)")
    p.add_argument("--form", choices=("block", "closed"),
                   help="Lemma 3 block form or Theorem 1 closed form "
                   "(default: the example's or the file's, else closed)")
    p.add_argument("--mu", type=float, metavar="X",
                   help="penalty: Lemma 3's mu (block) or Theorem 1's mu_bar (closed), dimensionless; "
                   f"default: the example's, the model file's, else {DEFAULT_MU:g} (printed)")
    p.add_argument("--beta", type=float, metavar="X",
                   help="block form only, > 1, dimensionless "
                   "(default: the example's or the file's, else 1.2)")
    if rho:
        p.add_argument("--rho", type=float, metavar="X", default=1.0,
                       help="scale the vertex matrices F_i by rho, dimensionless (as in the paper's margin "
                       "search)")


def resolve_settings(args: argparse.Namespace) -> Settings:
    """Turn the parsed model arguments into :class:`Settings`, applying the example or file defaults."""
    vehicle = args.example is not None and args.example not in examples.EXAMPLES
    if vehicle and args.example in vehicles.VEHICLES:
        v = vehicles.get_vehicle(args.example)  # what offboard fly flies: its model, weights and settings
        model, weights, form, mu, beta, label = v.model, v.weights, v.form, v.mu, v.beta, v.name
        states, inputs = v.layout.states, v.layout.inputs
    elif args.example is not None:
        ex = examples.get(args.example)
        model, weights, form, mu, beta, label = ex.model, ex.weights, ex.form, ex.mu, ex.beta, ex.name
        states, inputs = ex.states, ex.inputs
    else:
        mf = load_model_file(args.model)
        model, weights, label = mf.model, mf.weights, mf.model.name
        states, inputs = mf.labels()
        form, mu, beta, note = mf.design_settings()
        beta = mf.beta
        if note is not None and args.mu is None:
            print(f"rrlqr: warning: {note}; or pass --mu", file=sys.stderr)
    if args.form is not None:
        form = args.form
    if args.mu is not None:
        mu = args.mu
    if args.beta is not None:
        if form != "block":
            raise ValueError("--beta applies to the block form only (use --form block)")
        beta = args.beta
    mu = as_positive_scalar("--mu" if args.mu is not None else "mu", mu)
    if form == "block":
        beta = as_positive_scalar("--beta" if args.beta is not None else "beta",
                                  DEFAULT_BETA if beta is None else beta, greater_than=1.0)
    else:
        beta = None
    rho = getattr(args, "rho", 1.0)
    if rho is not None:
        if not (math.isfinite(rho) and rho >= 0):
            raise ValueError(f"rho must be a finite number >= 0, got {rho}")
        if rho != 1.0:
            model = model.scaled(rho)
    return Settings(model, weights, form, float(mu), beta, label, tuple(states), tuple(inputs))


def _rows(a: np.ndarray) -> list:
    return np.asarray(a, dtype=float).tolist()


def check_design(model: PolytopicModel, K: np.ndarray, *, what: str = "the gain") -> Any:
    """The margins of ``K`` over the polytope; :class:`rrlqr.UnsafeGainError` when it is not Schur stable.

    Parameters
    ----------
    model : PolytopicModel
    K : (m, n) ndarray
    what : str
        How the message names the gain.

    Returns
    -------
    StabilityMargins

    Raises
    ------
    UnsafeGainError
        One line naming the worst point and its spectral radius (the command exits with code 3).
    """
    m = stability_margins(model, K)
    if not m.stable:
        raise UnsafeGainError(f"{what} is not Schur stable over the polytope of model {model.name!r}: "
                              f"spectral radius {m.spectral_radius:.6f} at {m.worst_point}")
    return m


def warn_margins(margins: Any, *, prefix: str = "rrlqr") -> list[str]:
    """Print (stderr) and return the warnings of margins below :data:`rrlqr.DEFAULT_REQUIREMENTS`."""
    failed = margins.failures(DEFAULT_REQUIREMENTS)
    out = []
    if failed:
        out.append("below the default margins (rrlqr.DEFAULT_REQUIREMENTS; offboard fly refuses such a "
                   "gain): " + "; ".join(failed))
    for line in out:
        print(f"{prefix}: warning: {line}", file=sys.stderr)
    return out


# ---------------------------------------------------------------------------------------------------------
# design / export
# ---------------------------------------------------------------------------------------------------------
def _design_payload(args: argparse.Namespace) -> dict[str, Any]:
    st = resolve_settings(args)
    payload: dict[str, Any] = {
        "format": "rrlqr-gain", "version": 1, "model": st.label, "model_sha256": model_digest(st.model),
        "n": st.model.n, "m": st.model.m, "dt": st.model.dt, "form": st.form, "mu": st.mu, "beta": st.beta,
        "rho": args.rho, "states": list(st.states), "inputs": list(st.inputs),
        # the weights it was designed with: what a re-design of the same gain needs (offboard fly --online)
        "Q": _rows(np.asarray(st.weights.Q)), "R": _rows(np.asarray(st.weights.R)),
    }
    if args.horizon is not None:
        if args.horizon < 1:
            raise ValueError(f"--horizon must be >= 1, got {args.horizon}")
        hr = finite_horizon(st.model, st.weights, horizon=args.horizon, form=st.form, mu=st.mu, beta=st.beta)
        K, P, L = hr.K[0], hr.P[0], hr.L[0]
        change = float(np.linalg.norm(hr.P[0] - hr.P[1]) / max(np.linalg.norm(hr.P[0]), 1e-300))
        payload.update(method="horizon", horizon=args.horizon, iterations=args.horizon, residual=change,
                       K_sequence=[_rows(k) for k in hr.K])
    else:
        r = design(st.model, st.weights, form=st.form, mu=st.mu, beta=st.beta, method=args.method,
                   tol=args.tol, max_iter=args.max_iter)
        K, P, L = r.K, r.P, r.L
        payload.update(method=r.method, iterations=r.iterations, residual=r.residual)
    if args.horizon is None:  # a stationary gain must stabilize the polytope; its margins are recorded
        margins = check_design(st.model, K)
        warnings = warn_margins(margins)
        for line in feedback_warnings(st.model, st.weights, K, st.states, st.inputs, mu=st.mu):
            print(f"rrlqr: warning: {line}", file=sys.stderr)
            warnings.append(line)
        payload.update(spectral_radius=margins.spectral_radius, margins=margins.as_dict(),
                       margins_text=margins.describe(), warnings=warnings)
    else:
        payload.update(spectral_radius=spectral_radius(st.model, K))
    payload.update(K=_rows(K), P=_rows(P), L=_rows(L))
    return payload


def _labels(payload: dict[str, Any], key: str, count: int, prefix: str) -> list[str]:
    names = list(payload.get(key) or ())
    return names if len(names) == count else [f"{prefix}{i + 1}" for i in range(count)]


def _csv(payload: dict[str, Any]) -> str:
    """K as CSV: a header ``input,<state names>``, then one row per input, ``<input name>,<gains>``."""
    K = np.atleast_2d(np.asarray(payload["K"], dtype=float))
    m, n = K.shape
    states, inputs = _labels(payload, "states", n, "x"), _labels(payload, "inputs", m, "u")
    rows = [",".join(["input", *states])]
    rows += [",".join([name, *(f"{v + 0.0:.17g}" for v in row)]) for name, row in zip(inputs, K, strict=True)]
    return "\n".join(rows) + "\n"


def _text(payload: dict[str, Any]) -> str:
    lines = [f"model {payload['model']}  form {payload['form']}  mu {payload['mu']}"
             + (f"  beta {payload['beta']}" if payload.get("beta") is not None else "")
             + (f"  rho {payload['rho']:g}" if payload.get("rho") not in (None, 1.0) else "")]
    if "iterations" in payload:
        lines.append(f"method {payload.get('method')}  iterations {payload['iterations']}  "
                     f"residual {payload['residual']:.3e}  spectral radius {payload['spectral_radius']:.6f}")
    if payload.get("margins_text"):
        lines.append(f"margins: {payload['margins_text']}")
    K = np.atleast_2d(np.asarray(payload["K"], dtype=float))
    m, n = K.shape
    lines.append("K (u = K x; one row per input, one column per state):")
    lines.extend(gain_table(K, _labels(payload, "states", n, "x"), _labels(payload, "inputs", m, "u")))
    return "\n".join(lines) + "\n"


def gain_table(K: Any, states: Sequence[str], inputs: Sequence[str], *, width: int = 110,
               indent: str = "  ") -> list[str]:
    """A gain as text lines: one row per input, named on the left; one column per state, named on top.

    Columns that do not fit in ``width`` characters go on in further blocks, each under its own names, so
    that every number stands under the state it multiplies (an identified model has a dozen or more).

    Parameters
    ----------
    K : (m, n) array_like
        The gain, in the units of the names (input units per state unit).
    states : sequence of n str
        Column names (the state vector's labels).
    inputs : sequence of m str
        Row names (the input vector's labels).
    width : int, optional
        Largest line length, characters (one column per block at least).
    indent : str, optional
        Put in front of every line.

    Returns
    -------
    list of str
    """
    K = np.atleast_2d(np.asarray(K, dtype=float))
    m, n = K.shape
    if len(states) != n or len(inputs) != m:
        raise ValueError(f"gain_table: K is {m}x{n} but {len(inputs)} input and {len(states)} state names "
                         "were given")
    cells = [[f"{v + 0.0:.6g}" for v in row] for row in K]  # + 0.0: no "-0"
    col = [max(len(states[j]), *(len(cells[i][j]) for i in range(m))) for j in range(n)]
    left = max(len(name) for name in inputs) + 1
    lines: list[str] = []
    start = 0
    while start < n:
        stop, used = start + 1, len(indent) + left + 2 + col[start]
        while stop < n and used + 2 + col[stop] <= width:
            used += 2 + col[stop]
            stop += 1
        block = range(start, stop)
        lines.append(indent + " " * left + "".join(f"  {states[j]:>{col[j]}}" for j in block))
        lines.extend(indent + f"{name + ':':>{left}}" + "".join(f"  {row[j]:>{col[j]}}" for j in block)
                     for name, row in zip(inputs, cells, strict=True))
        start = stop
    return lines


#: A prefix of the C header's names: a letter, then letters and digits with single underscores between them
#: (no leading underscore: reserved in C; no trailing one: the names add ``_N``, ``_K``, ...).
_C_PREFIX = re.compile(r"[A-Za-z](?:_?[A-Za-z0-9])*")


def c_prefix(model_name: str) -> str:
    """The default prefix of a C header's names: ``RRLQR_`` and the model name made a C identifier.

    Every run of characters other than ASCII letters and digits becomes one ``_``, and letters are upper
    case: model ``identified`` gives ``RRLQR_IDENTIFIED`` (names ``RRLQR_IDENTIFIED_K``, ...), model
    ``my drone-2`` ``RRLQR_MY_DRONE_2``, a name with no letter or digit ``RRLQR``.

    Examples
    --------
    >>> c_prefix("my drone-2")
    'RRLQR_MY_DRONE_2'
    """
    core = re.sub(r"[^A-Za-z0-9]+", "_", str(model_name)).strip("_").upper()
    return f"RRLQR_{core}" if core else "RRLQR"


def check_c_prefix(prefix: str, *, option: str = "--prefix") -> str:
    """``prefix`` if it can start the names of a C header (:data:`_C_PREFIX`), else a one-line ValueError."""
    if not isinstance(prefix, str) or not _C_PREFIX.fullmatch(prefix):
        raise ValueError(f"{option} must be a C identifier: a letter, then letters, digits and single "
                         f"underscores, not ending in '_' (e.g. DRONE1), got {prefix!r}")
    return prefix


def gain_digest(K: np.ndarray, dt: float, model_sha256: str | None) -> str:
    """SHA-256 of a gain ``K (m, n)``, its sample time ``dt`` (s) and its model's hash (a hex string)."""
    K = np.atleast_2d(np.asarray(K, dtype=float)) + 0.0  # -0.0 is 0.0 (as the header prints it)
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(K, dtype="<f8").tobytes())
    h.update(str(K.shape).encode())
    h.update(repr(float(dt)).encode())
    h.update(str(model_sha256 or "").encode())
    return h.hexdigest()


def _comment(text: str) -> str:
    """``text`` safe inside a C block comment (no ``*/``, no line breaks)."""
    return re.sub(r"[\x00-\x1f\x7f]", " ", str(text)).replace("*/", "* /")


def _c_header(payload: dict[str, Any], prefix: str | None = None) -> str:
    """K as a C header whose names start with ``prefix`` (default :func:`c_prefix` of the model name).

    The names are ``PREFIX_N``, ``PREFIX_M`` (macros), ``PREFIX_DT`` (s) and ``PREFIX_K[m][n]`` (static
    const double); the include guard holds the prefix and the gain's hash (:func:`gain_digest`), so that two
    headers never share one unless they hold the same gain under the same names. A comment gives the
    order and units of x and u, dt and the model's hash.
    """
    K = np.atleast_2d(np.asarray(payload["K"], dtype=float))
    m, n = K.shape
    states, inputs = _labels(payload, "states", n, "x"), _labels(payload, "inputs", m, "u")
    name = str(payload.get("model") or "model")
    prefix = c_prefix(name) if prefix is None else check_c_prefix(prefix)
    dt = float(payload.get("dt") or 1.0)
    digest = gain_digest(K, dt, payload.get("model_sha256"))
    guard = f"{prefix}_GAIN_{digest[:16].upper()}_H"
    beta = payload.get("beta")
    rho = payload.get("rho")
    mu = payload.get("mu")
    settings = ", ".join(part for part in (
        f"form {payload.get('form')}" if payload.get("form") else "",
        f"mu {mu:g}" if mu is not None else "", f"beta {beta:g}" if beta else "",
        f"rho {rho:g} (vertices F_i scaled)" if rho not in (None, 1.0) else "") if part) or "settings unknown"
    lines = ["/*", f" * rrlqr gain for model '{_comment(name)}': u = K x,",
             " * K[i][j] is the gain from state j to input i.",
             f" * {_comment(settings)}; sample time dt = {dt:.17g} s ({1.0 / dt:g} Hz).",
             f" * model sha256: {_comment(payload.get('model_sha256') or 'not recorded')}",
             f" * gain sha256: {digest} (K, dt and the model hash)",
             f" * names: {prefix}_N (n), {prefix}_M (m), {prefix}_DT (s), {prefix}_K[m][n]",
             " * (another prefix: rrlqr export --prefix NAME; each gain of a program needs its own).",
             " * Units are the suffixes of the names (_m, _m_s, _rad, _rad_s); plain x<i>, u<i> are in the",
             " * model's own units.",
             f" * state x, n = {n}, in order:"]
    lines += [f" *   x[{j}] {_comment(label)}" for j, label in enumerate(states)]
    lines.append(f" * input u, m = {m}, in order:")
    lines += [f" *   u[{i}] {_comment(label)}" for i, label in enumerate(inputs)]
    lines.append(" */")
    body = ",\n".join("    {" + ", ".join(f"{v + 0.0:.17g}" for v in row) + "}" for row in K)
    return ("\n".join(lines) + "\n"
            f"#ifndef {guard}\n#define {guard}\n\n"
            f"#define {prefix}_N {n}\n#define {prefix}_M {m}\n"
            f"static const double {prefix}_DT = {dt:.17g};\n"
            f"static const double {prefix}_K[{prefix}_M][{prefix}_N] = {{\n{body}\n}};\n\n"
            f"#endif /* {guard} */\n")


def _write(payload: dict[str, Any], fmt: str, output: Path | None, prefix: str | None = None) -> None:
    if fmt == "npz":
        if output is None:
            raise ValueError("--format npz needs --output FILE (binary output)")
        keys = ("K", "P", "L", "K_sequence")
        arrays = {k: np.asarray(v, dtype=float) for k, v in payload.items() if k in keys}
        meta = {k: v for k, v in payload.items() if k not in arrays}
        np.savez(output, **arrays, meta=json.dumps(jsonable(meta)))
        return
    if fmt == "json":
        text = json.dumps(jsonable({k: v for k, v in payload.items() if k != "margins_text"})) + "\n"
    elif fmt == "csv":
        text = _csv(payload)
    elif fmt == "c":
        text = _c_header(payload, prefix)
    else:
        text = _text(payload)
    if output is None:
        sys.stdout.write(text)
    else:
        try:
            output.write_text(text)
        except OSError as exc:
            raise ValueError(f"cannot write {output}: {exc.strerror or exc}") from None


def _check_prefix(args: argparse.Namespace) -> None:
    """``--prefix`` names the C header's identifiers: refused with another format, checked before any work."""
    if args.prefix is None:
        return
    if args.format != "c":
        raise ValueError(f"--prefix applies to --format c (the names in the C header), not --format "
                         f"{args.format}")
    check_c_prefix(args.prefix)


def _cmd_design(args: argparse.Namespace) -> int:
    if args.format == "npz" and args.output is None:
        raise ValueError("--format npz needs --output FILE (binary output)")
    _check_prefix(args)
    _write(_design_payload(args), args.format, args.output, args.prefix)
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    _check_prefix(args)
    g = load_gain(args.gain)
    payload = {"model": g.model, "form": g.form, "mu": g.mu, "beta": g.beta, "dt": g.dt, "K": _rows(g.K),
               "model_sha256": g.model_sha256, "rho": g.rho, "states": list(g.states),
               "inputs": list(g.inputs)}
    # carried over when the gain file records them
    sections = {"margins": g.margins, "knobs": g.knobs}
    weights = {"Q": g.Q, "R": g.R}
    payload.update({key: value for key, value in sections.items() if value is not None})
    payload.update({key: _rows(value) for key, value in weights.items() if value is not None})
    _write(payload, args.format, args.output, args.prefix)
    return 0


# ---------------------------------------------------------------------------------------------------------
# margin
# ---------------------------------------------------------------------------------------------------------
def _cmd_margin(args: argparse.Namespace) -> int:
    st = resolve_settings(args)
    for name in ("rho_max", "rho_step", "tol"):
        as_positive_scalar(f"--{name.replace('_', '-')}", getattr(args, name))
    if args.points < 2:
        raise ValueError(f"--points must be >= 2, got {args.points}")
    bar = progress_bar(0, "margin")

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        res = robustness_margin(st.model, st.weights, form=st.form, mu=st.mu, beta=st.beta,
                                method=args.method, rho_max=args.rho_max, rho_step=args.rho_step,
                                tol=args.tol, points=args.points, progress=progress)
    finally:
        bar.close()
    if res.rho_bar == 0.0:
        at = ("even on the nominal model (rho = 0)" if res.rho_unstable == 0.0
              else f"already at rho = {res.rho_unstable:.5f}")
        raise UnsafeGainError(f"rho_bar = 0: the model is not stabilized at rho = 1: the gain designed for "
                              f"it is not Schur stable {at} (closed-loop radius {res.radius:.6f}); check the "
                              "model (rrlqr design names the worst vertex)")
    if res.rho_bar < 1.0 and not res.reached_limit:
        print(f"rrlqr: warning: rho_bar = {res.rho_bar:.5f} < 1: the model as given (rho = 1) is beyond the "
              "margin of its own design", file=sys.stderr)
    payload = {"model": st.label, "form": st.form, "mu": st.mu, "beta": st.beta, "rho_bar": res.rho_bar,
               "radius": res.radius, "rho_unstable": json_number(res.rho_unstable),
               "reached_limit": res.reached_limit, "evaluations": res.evaluations, "rho_step": args.rho_step,
               "tol": args.tol, "points": args.points}
    if args.format == "json":
        sys.stdout.write(json.dumps(payload) + "\n")
    else:
        if res.reached_limit:
            sys.stdout.write(f"rho_bar at least {res.rho_bar:g} (the search limit --rho-max: stable at every "
                             f"rho scanned; closed-loop radius there {res.radius:.6f}; "
                             f"{res.evaluations} designs)\n")
        else:
            sys.stdout.write(f"rho_bar = {res.rho_bar:.5f} (closed-loop radius there {res.radius:.6f}; "
                             f"unstable at {res.rho_unstable:.5f}; {res.evaluations} designs)\n")
    return 0


# ---------------------------------------------------------------------------------------------------------
# parser
# ---------------------------------------------------------------------------------------------------------
def _add_prefix_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--prefix", metavar="NAME",
                   help="--format c: the names in the header are NAME_N, NAME_M, NAME_DT and NAME_K, NAME "
                   "a C identifier (default: RRLQR_ and the model name made one, e.g. RRLQR_PX4); give each "
                   "gain of one program its own")


def build_parser() -> argparse.ArgumentParser:
    """The ``rrlqr`` argument parser."""
    parser = OneLineParser(prog="rrlqr", description="Robust recursive regulator for polytopic systems "
                     "(Bueno, Rocha, Terra, IEEE Access 2021).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser, metavar="COMMAND")

    d = sub.add_parser("design", help="design a gain (infinite or finite horizon)",
                       description="Design the robust regulator gain. Defaults per example are the paper's "
                       f"settings: {_EXAMPLE_HELP}.")
    add_model_arguments(d)
    d.add_argument("--horizon", type=int, metavar="N",
                   help="finite horizon N, number of steps (K is K_0; K_sequence lists K_0..K_{N-1})")
    d.add_argument("--method", choices=("iterate", "dare", "doubling"), default="iterate",
                   help="iterate the recursion from P0 (the paper's procedure), or solve the DARE "
                   "of Theorem 2 by scipy's Schur method (dare) or by structure-preserving doubling")
    d.add_argument("--tol", type=float, default=1e-12, metavar="X",
                   help="convergence tolerance of iterate: relative change of P per step, dimensionless")
    d.add_argument("--max-iter", type=int, default=100_000, metavar="N",
                   help="iteration limit of iterate, number of steps")
    d.add_argument("--format", choices=("json", "csv", "npz", "text", "c"), default="text",
                   help="json: the gain file other tools read; csv: K with a header; npz: K, P, L and the "
                   "metadata; text: a summary; c: a C header")
    d.add_argument("--output", type=Path, metavar="FILE", help="write to FILE instead of stdout")
    _add_prefix_argument(d)
    d.set_defaults(func=_cmd_design)

    e = sub.add_parser("export", help="convert a gain file (from design --format json) to another format")
    e.add_argument("gain", type=Path, metavar="GAIN_FILE")
    e.add_argument("--format", choices=("json", "csv", "npz", "text", "c"), default="c",
                   help="c: a C header with K; csv: K with a header; json, npz, text as for design")
    e.add_argument("--output", type=Path, metavar="FILE", help="write to FILE instead of stdout")
    _add_prefix_argument(e)
    e.set_defaults(func=_cmd_export)

    mg = sub.add_parser("margin", help="robustness margin rho_bar (scan, then bisect)",
                        description="Largest rho such that for every rho' <= rho the gain designed for the "
                        "vertices (rho' F_i, G_i) keeps the closed loop Schur stable over that polytope.")
    add_model_arguments(mg, rho=False)
    mg.add_argument("--method", choices=("iterate", "dare", "doubling"), default="dare",
                    help="solver of each design (as for design --method)")
    mg.add_argument("--rho-max", type=float, default=20.0, metavar="X",
                    help="largest rho scanned (rho scales the vertices F_i, dimensionless)")
    mg.add_argument("--rho-step", type=float, default=0.01, metavar="X",
                    help="scan step of rho, dimensionless")
    mg.add_argument("--tol", type=float, default=1e-5, metavar="X",
                    help="bisection tolerance on rho, dimensionless")
    mg.add_argument("--points", type=int, default=201, metavar="N",
                    help="number of simplex points at which the spectral radius is evaluated")
    mg.add_argument("--format", choices=("json", "text"), default="text", help="output format")
    mg.set_defaults(func=_cmd_margin)

    from . import _cli_compare, _cli_montecarlo, _cli_tune  # each adds its sub-command

    _cli_tune.register(sub)
    _cli_compare.register(sub)
    _cli_montecarlo.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rrlqr`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConvergenceError as exc:
        print(f"rrlqr: did not converge: {exc} (residual {exc.residual:.3e} after {exc.iterations} "
              "iterations)", file=sys.stderr)
        return 3
    except UnsafeGainError as exc:
        print(f"rrlqr: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 3
    except MissingExtraError as exc:
        print(f"rrlqr: error: {exc}", file=sys.stderr)
        return 4
    except ModuleNotFoundError as exc:
        if exc.name != "matplotlib":
            raise
        print("rrlqr: error: plotting needs matplotlib: install the 'plot' extra (pip install 'rrlqr[plot]')",
              file=sys.stderr)
        return 4
    except ValueError as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"rrlqr: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rrlqr: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
