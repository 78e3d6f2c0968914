"""Model files in, gain files out.

Model file (JSON or TOML), matrices as lists of rows::

    F0 = [[...], ...]      # (n, n)
    G0 = [[...], ...]      # (n, m)
    F  = [F_1, ..., F_V]   # V matrices (n, n)
    G  = [G_1, ..., G_V]   # V matrices (n, m)
    Q  = [[...]]           # (n, n), symmetric positive definite
    R  = [[...]]           # (m, m), symmetric positive definite
    P0 = [[...]]           # optional, (n, n); default I_n
    mu = 1e10              # optional design defaults
    beta = 1.2
    form = "closed"
    dt = 0.01
    name = "my-model"
    states = ["vn", ...]   # optional: names of the n states (vocabulary in rrlqr._layout); required when
    inputs = ["sp_vn", ...]  # the model is not the built-in 8-state, 4-input vehicle layout
    identification = {...}   # optional, written by ``offboard identify`` (ignored by the design)

Gain file (JSON): the object printed by ``rrlqr design --format json`` (keys ``K``, ``P``, ``L``,
``iterations``, ``residual``, ``spectral_radius``, ``form``, ``mu``, ``beta``, ``dt``, ``model``,
``model_sha256``, ``n``, ``m``, and ``K_sequence`` for finite horizons), read back by :func:`load_gain`.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._layout import check_layout_names
from ._model import PolytopicModel, Weights
from ._validation import as_matrix

__all__ = ["GainFile", "ModelFile", "load_gain", "load_model_file", "model_digest", "parse_model"]

GAIN_FORMAT = "rrlqr-gain"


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


def _read_mapping(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read {p}: {exc.strerror or exc}") from None
    try:
        if p.suffix.lower() == ".toml":
            data = tomllib.loads(raw.decode("utf-8"))
        else:
            data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        kind = "TOML" if p.suffix.lower() == ".toml" else "JSON"
        raise ValueError(f"{p} is not valid {kind}: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{p} must hold an object/table at the top level")
    return data


def parse_model(data: dict[str, Any], *, name: str = "model") -> ModelFile:
    """Build a :class:`ModelFile` from a mapping with the keys of the model file format."""
    missing = [k for k in ("F0", "G0", "F", "G", "Q", "R") if k not in data]
    if missing:
        raise ValueError(f"model file is missing key(s): {', '.join(missing)}")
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
    states, inputs = data.get("states"), data.get("inputs")
    for key, names in (("states", states), ("inputs", inputs)):
        if names is not None and not (isinstance(names, list) and all(isinstance(v, str) for v in names)):
            raise ValueError(f"{key} must be a list of names")
    if states is not None or inputs is not None:
        check_layout_names(states, inputs, n, m)
    return ModelFile(model, weights, None if mu is None else float(mu), None if beta is None else float(beta),
                     form, None if states is None else tuple(states),
                     None if inputs is None else tuple(inputs))


def load_model_file(path: str | Path) -> ModelFile:
    """Read a JSON or TOML model file (format in the module documentation)."""
    return parse_model(_read_mapping(path), name=Path(path).stem)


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
    """A gain read back from a gain file: ``K (m, n)``, its sample time and provenance."""

    K: np.ndarray
    dt: float
    model: str
    model_sha256: str | None
    form: str | None
    mu: float | None
    beta: float | None


def load_gain(path: str | Path) -> GainFile:
    """Read a gain file written by ``rrlqr design --format json`` (or any JSON object with a key ``K``)."""
    data = _read_mapping(path)
    if "K" not in data:
        raise ValueError(f"{path} has no key 'K' (not a gain file)")
    K = as_matrix("K", data["K"])
    if K.ndim != 2:
        raise ValueError(f"K in {path} must be a matrix (list of rows), got {K.ndim} dimension(s)")
    dt = data.get("dt", 1.0)
    beta = data.get("beta")
    return GainFile(K, float(dt), str(data.get("model", Path(path).stem)), data.get("model_sha256"),
                    data.get("form"), None if data.get("mu") is None else float(data["mu"]),
                    None if beta is None or (isinstance(beta, float) and math.isnan(beta)) else float(beta))
