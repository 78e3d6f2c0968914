"""Model files in, gain files out.

Model file (JSON or TOML), matrices as lists of rows::

    F0 = [[...], ...]      # (n, n)
    G0 = [[...], ...]      # (n, m)
    F  = [F_1, ..., F_V]   # V matrices (n, n)
    G  = [G_1, ..., G_V]   # V matrices (n, m)
    Q  = [[...]]           # (n, n), symmetric positive definite
    R  = [[...]]           # (m, m), symmetric positive definite
    P0 = [[...]]           # optional, (n, n); default I_n
    mu = 1e10              # optional design defaults (see ModelFile.design_settings when absent)
    beta = 1.2
    form = "closed"
    dt = 0.01
    name = "my-model"
    states = ["vn", ...]   # optional: names of the n states (the vehicle tools need the vocabulary of
    inputs = ["sp_vn", ...]  # rrlqr._layout unless the model is the built-in 8-state, 4-input layout)
    identification = {...}   # optional, written by ``offboard identify`` (ignored by the design)
    tuning = {...}           # optional, written by ``offboard identify``: the knobs ``rrlqr tune`` chose

Any other key is refused with the key it most likely means (``mu_bar``: did you mean ``mu``?), the rule of
every file of settings (:func:`rrlqr.validation.check_keys`).

Gain file (JSON): the object printed by ``rrlqr design --format json`` (keys ``K``, ``P``, ``L``,
``iterations``, ``residual``, ``spectral_radius``, ``form``, ``mu``, ``beta``, ``dt``, ``model``,
``model_sha256``, ``n``, ``m``, ``rho``, ``states``, ``inputs``, ``Q`` and ``R`` (the weights it was
designed with), ``margins`` (the gain's :meth:`rrlqr.StabilityMargins.as_dict` over the polytope it was
designed for), and ``K_sequence`` for finite horizons) or written by ``rrlqr tune --output`` (the same
keys but ``Q`` and ``R``, plus ``knobs``: the tuned knobs, weights and criterion), read back by
:func:`load_gain`. Files without ``margins``, ``knobs`` or weights (older ones) are read all the same.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._model import PolytopicModel, Weights
from ._validation import as_matrix
from .validation import check_keys

__all__ = ["DEFAULT_BETA", "DEFAULT_FORM", "DEFAULT_MU", "GainFile", "ModelFile", "check_gain_for_model",
           "load_gain", "load_model_file", "model_digest", "parse_model", "read_mapping"]

GAIN_FORMAT = "rrlqr-gain"

#: Penalty used when a model file gives no ``mu``: Lemma 3's ``mu`` or Theorem 1's ``mu_bar``. In the paper's
#: Table 1 the margin no longer changes from ``mu = 1e10`` on (1.91300 at 1e10 and 1e12), and the closed form
#: is computed accurately for any ``mu_bar`` (square-root form), so 1e10 is inside the flat region for both.
DEFAULT_MU = 1e10
#: ``beta`` of the block form when a model file gives none: the value that reproduces Table 1.
DEFAULT_BETA = 1.2
#: Form used when a model file names none: Theorem 1.
DEFAULT_FORM = "closed"

#: The keys of a model file (module documentation); any other is refused.
MODEL_KEYS = ("F0", "G0", "F", "G", "Q", "R", "P0", "mu", "beta", "form", "dt", "name", "states", "inputs",
              "identification", "tuning")
#: Other names of model-file keys, suggested when a file uses them: Theorem 1's ``mu_bar`` is ``mu``.
MODEL_KEY_ALIASES = {"mu_bar": "mu", "mubar": "mu"}


@dataclass(frozen=True, eq=False)
class ModelFile:
    """A model read from a file, with its weights and the design settings it names (``None`` if absent)."""

    model: PolytopicModel
    weights: Weights
    mu: float | None
    beta: float | None
    form: str | None
    states: tuple[str, ...] | None = None
    inputs: tuple[str, ...] | None = None

    def labels(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """Names of the states and inputs: the file's, else ``x1..xn`` and ``u1..um``."""
        return (self.states or tuple(f"x{i + 1}" for i in range(self.model.n)),
                self.inputs or tuple(f"u{i + 1}" for i in range(self.model.m)))

    def design_settings(self) -> tuple[str, float, float | None, str | None]:
        """The design settings of the file, with the documented defaults for what it leaves out.

        The one rule for every tool that designs from a model file (``rrlqr design``, ``offboard fly``).

        Returns
        -------
        form : {"closed", "block"}
            The file's ``form``, else :data:`DEFAULT_FORM`.
        mu : float
            The file's ``mu``, else :data:`DEFAULT_MU` (1e10, in the flat region of the paper's Table 1).
        beta : float or None
            Block form: the file's ``beta``, else :data:`DEFAULT_BETA`; ``None`` for the closed form.
        note : str or None
            A one-line note saying which default was used for ``mu`` (``None`` when the file gives it), for
            the tool to print.
        """
        form = self.form or DEFAULT_FORM
        mu = DEFAULT_MU if self.mu is None else self.mu
        beta = (DEFAULT_BETA if self.beta is None else self.beta) if form == "block" else None
        note = None
        if self.mu is None:
            note = (f"model {self.model.name!r} has no 'mu': using the default mu = {DEFAULT_MU:g} without "
                    "tuning (flat region of the paper's Table 1; against Q this large a mu can remove the "
                    "position feedback: choose it with rrlqr tune)")
        return form, mu, beta, note


def read_mapping(path: str | Path, *, what: str = "", known: Iterable[str] | None = None,
                 aliases: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The top-level table of a JSON or TOML file (model, gain, family or airframe file), as read.

    The one reader of every file of settings: with ``known`` it also applies their one rule on keys
    (:func:`rrlqr.validation.check_keys`), naming the file.

    Parameters
    ----------
    path : str or Path
        The file: TOML when its suffix is ``.toml``, else JSON.
    what : str, optional
        What the file is, for the messages (``"family file"``: ``cannot read the family file PATH``).
    known : iterable of str, optional
        The top-level keys the reader understands; another is refused, with the key it most likely means.
    aliases : mapping of str to str, optional
        Other names of known keys, suggested first (with ``known``).

    Raises
    ------
    ValueError
        Unreadable file, invalid JSON/TOML, a top level that is not a table, or (with ``known``) an
        unknown key (one line).
    """
    p = Path(path)
    named = f"the {what} {p}" if what else str(p)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read {named}: {exc.strerror or exc}") from None
    try:
        if p.suffix.lower() == ".toml":
            data = tomllib.loads(raw.decode("utf-8"))
        else:
            data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        kind = "TOML" if p.suffix.lower() == ".toml" else "JSON"
        raise ValueError(f"{named} is not valid {kind}: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{named} must hold an object/table at the top level")
    if known is not None:
        check_keys(data, known, where=named, aliases=aliases)
    return data


def parse_model(data: dict[str, Any], *, name: str = "model", where: str = "the model") -> ModelFile:
    """Build a :class:`ModelFile` from a mapping with the keys of the model file format.

    Parameters
    ----------
    data : dict
        The mapping (:data:`MODEL_KEYS`; matrices as lists of rows).
    name : str
        The model's name when ``data`` has no ``name``.
    where : str
        What ``data`` is, for the messages (``"model file m.json"``).

    Raises
    ------
    ValueError
        A key that is not a model-file key (with the key it most likely means), a missing matrix, or bad
        values.
    """
    check_keys(data, MODEL_KEYS, where=where, aliases=MODEL_KEY_ALIASES)
    missing = [k for k in ("F0", "G0", "F", "G", "Q", "R") if k not in data]
    if missing:
        raise ValueError(f"{where} is missing key(s): {', '.join(missing)}")
    model = PolytopicModel(data["F0"], data["G0"], data["F"], data["G"], dt=data.get("dt", 1.0),
                           name=str(data.get("name", name)))
    n, m = model.n, model.m
    Q = as_matrix("Q", data["Q"], shape=(n, n))
    R = as_matrix("R", data["R"], shape=(m, m))
    P0 = as_matrix("P0", data["P0"], shape=(n, n)) if "P0" in data else np.eye(n)
    weights = Weights(Q, R, P0)
    form = data.get("form")
    if form is not None and form not in ("block", "closed"):
        raise ValueError(f"form must be 'block' or 'closed', got {form!r}")
    mu = data.get("mu")
    beta = data.get("beta")
    states = _labels(data, "states", n)
    inputs = _labels(data, "inputs", m)
    return ModelFile(model, weights, None if mu is None else float(mu), None if beta is None else float(beta),
                     form, states, inputs)


def _labels(data: dict[str, Any], key: str, count: int,
            prefix: str | None = None) -> tuple[str, ...] | None:
    """The names under ``key`` (``count`` non-empty strings); absent: ``prefix1..``, or None without one."""
    if key not in data:
        return None if prefix is None else tuple(f"{prefix}{i + 1}" for i in range(count))
    value = data[key]
    if not isinstance(value, list) or len(value) != count or not all(isinstance(v, str) and v for v in value):
        raise ValueError(f"{key} must be a list of {count} names, got {value!r}")
    return tuple(value)


def load_model_file(path: str | Path) -> ModelFile:
    """Read a JSON or TOML model file (format in the module documentation)."""
    return parse_model(read_mapping(path, what="model file"), name=Path(path).stem,
                       where=f"the model file {path}")


def model_digest(model: PolytopicModel) -> str:
    """SHA-256 of the model's matrices and dt (identifies the model a gain was designed for)."""
    h = hashlib.sha256()
    for a in (model.F0, model.G0, model.F, model.G):
        h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
        h.update(str(a.shape).encode())
    h.update(repr(float(model.dt)).encode())
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class GainFile:
    """A gain read back from a gain file: ``K (m, n)``, its sample time and provenance.

    ``margins`` and ``knobs`` are the file's sections of those names (``None`` when absent): the margins
    recorded when the gain was written, and the knobs ``rrlqr tune`` chose. ``Q`` and ``R`` are the weights
    the gain was designed with, when the file records them (``None`` otherwise; shapes as written, checked
    by whoever re-designs with them).
    """

    K: np.ndarray
    dt: float
    model: str
    model_sha256: str | None
    form: str | None
    mu: float | None
    beta: float | None
    rho: float | None = None
    states: tuple[str, ...] = ()
    inputs: tuple[str, ...] = ()
    margins: dict[str, Any] | None = None
    knobs: dict[str, Any] | None = None
    Q: np.ndarray | None = None
    R: np.ndarray | None = None


def _gain_weights(data: Mapping[str, Any], path: str | Path) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``Q`` and ``R`` of a gain file: at the top level (``rrlqr design``), in a ``weights`` section, or in
    ``knobs`` (``rrlqr tune``); ``(None, None)`` when it records neither."""
    for section in (data, data.get("weights"), data.get("knobs")):
        if isinstance(section, Mapping) and "Q" in section and "R" in section:
            try:
                return as_matrix("Q", section["Q"]), as_matrix("R", section["R"])
            except ValueError as exc:
                raise ValueError(f"{path}: {exc}") from None
    return None, None


def load_gain(path: str | Path) -> GainFile:
    """Read a gain file written by ``rrlqr design --format json`` (or any JSON object with a key ``K``)."""
    data = read_mapping(path)
    if "K" not in data:
        raise ValueError(f"{path} has no key 'K' (not a gain file)")
    K = as_matrix("K", data["K"])
    if K.ndim != 2:
        raise ValueError(f"K in {path} must be a matrix (list of rows), got {K.ndim} dimension(s)")
    dt = data.get("dt", 1.0)
    beta = data.get("beta")
    if isinstance(beta, float) and math.isnan(beta):
        beta = None
    rho = data.get("rho")
    m, n = K.shape
    labels = {"states": _labels(data, "states", n, "x"), "inputs": _labels(data, "inputs", m, "u")}
    for key in ("margins", "knobs"):
        if data.get(key) is not None and not isinstance(data[key], dict):
            raise ValueError(f"{path}: '{key}' must be an object")
    Q, R = _gain_weights(data, path)
    try:
        return GainFile(K, float(dt), str(data.get("model", Path(path).stem)), data.get("model_sha256"),
                        data.get("form"), None if data.get("mu") is None else float(data["mu"]),
                        None if beta is None else float(beta), None if rho is None else float(rho), **labels,
                        margins=data.get("margins"), knobs=data.get("knobs"), Q=Q, R=R)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: dt, mu, beta and rho must be numbers") from None


def check_gain_for_model(gain: GainFile, model: PolytopicModel, *, source: str = "the gain file") -> None:
    """Refuse a gain that was not designed for ``model``; the one compatibility rule of every tool.

    A gain fits when its shape is ``(m, n)``, its sample time equals ``model.dt`` and, when the gain file
    records the model's hash (:func:`model_digest`), the hash is that of ``model``. The message says what
    differs: the shape, the sample time, the vertex scaling ``rho`` the gain was designed with
    (``rrlqr design --rho``), or the matrices themselves (both hashes shown).

    Parameters
    ----------
    gain : GainFile
        A gain read by :func:`load_gain`.
    model : PolytopicModel
        The model the gain is about to be used on (``n`` states, ``m`` inputs, ``dt`` in s).
    source : str
        How to name the gain in the message (e.g. ``"--gain g.json"``).

    Raises
    ------
    ValueError
        One line naming ``source``, the model, and each difference found.
    """
    expected = (model.m, model.n)
    if gain.K.shape != expected:
        raise ValueError(f"{source}: K has shape {gain.K.shape}, model {model.name!r} needs {expected} "
                         f"(m inputs x n states)")
    differences = []
    rho = 1.0 if gain.rho is None else gain.rho
    if rho != 1.0:
        differences.append(f"designed with the vertices scaled by rho = {rho:g} (rrlqr design --rho), "
                           "the model as given is rho = 1")
    if not math.isclose(gain.dt, model.dt, rel_tol=1e-9):
        differences.append(f"dt {gain.dt:g} s, the model {model.dt:g} s")
    digest = model_digest(model)
    if gain.model_sha256 is not None and gain.model_sha256 != digest:
        try:  # the model as the gain file describes it: is rho or dt all that differs?
            described = PolytopicModel(model.F0, model.G0, rho * model.F, model.G, dt=gain.dt)
            explained = differences and gain.model_sha256 == model_digest(described)
        except ValueError:
            explained = False
        if not explained:
            differences.append(f"different matrices (model hash {gain.model_sha256[:12]} in the gain file, "
                               f"{digest[:12]} here)")
    if differences:
        raise ValueError(f"{source} (designed for {gain.model!r}) does not fit model {model.name!r}: "
                         + "; ".join(differences))
