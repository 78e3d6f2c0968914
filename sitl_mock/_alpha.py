"""Where the uncertain parameter ``alpha_k`` of eq. (1) comes from at every physics step.

An :class:`AlphaSource` is called once per step with the step index ``k`` and the simulated time
``t_s = k dt`` and returns a point of the unit simplex (``V`` non-negative weights summing to 1):

* :class:`FixedAlpha`: the same point at every step (``"fixed:0.25,0.75"``; ``"fixed"`` alone is the
  centroid ``1/V``).
* :class:`RandomAlpha`: a fresh point drawn uniformly on the simplex (Dirichlet(1, ..., 1)) at every step from
  a seeded generator (``"random"``): the same seed gives the same sequence.
* :class:`ScriptedAlpha`: piecewise constant in simulated time, read from a text file (``"script:FILE"``),
  one row per breakpoint ``t_s a_1 ... a_V`` (commas or blanks, ``#`` starts a comment, times strictly
  increasing); ``alpha(t)`` is the row with the largest ``t_s <= t`` (the first row before that).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["AlphaSource", "FixedAlpha", "RandomAlpha", "ScriptedAlpha", "parse_alpha"]

_SIMPLEX_TOL = 1e-6


@runtime_checkable
class AlphaSource(Protocol):
    """A source of simplex points, one per physics step.

    Attributes
    ----------
    V : int
        Number of polytope vertices (length of every returned point).
    """

    V: int

    def __call__(self, k: int, t_s: float) -> np.ndarray:
        """Return ``alpha_k``, shape ``(V,)``, for step ``k`` at simulated time ``t_s`` (s)."""
        ...


def _simplex_point(name: str, values: object, V: int) -> np.ndarray:
    try:
        a = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {V} numbers, got {values!r}") from None
    if a.shape != (V,):
        raise ValueError(f"{name} must have {V} entries (the model has V={V} vertices), got {a.shape[0]}")
    if not np.all(np.isfinite(a)) or np.any(a < 0) or abs(float(a.sum()) - 1.0) > _SIMPLEX_TOL:
        raise ValueError(f"{name} must lie on the simplex (non-negative, summing to 1), got {a.tolist()}")
    a.flags.writeable = False
    return a


class FixedAlpha:
    """The same simplex point at every step.

    Parameters
    ----------
    alpha : (V,) array_like
        Non-negative weights summing to 1.
    """

    def __init__(self, alpha: object) -> None:
        a = np.asarray(alpha, dtype=float).reshape(-1)
        self.V = int(a.shape[0])
        self._alpha = _simplex_point("alpha", a, self.V)

    def __call__(self, k: int, t_s: float) -> np.ndarray:
        return self._alpha.copy()

    def __repr__(self) -> str:
        return f"FixedAlpha({self._alpha.tolist()})"


class RandomAlpha:
    """A point drawn uniformly on the simplex at every step (Dirichlet with all concentrations 1).

    Parameters
    ----------
    V : int
        Number of vertices.
    seed : int or numpy.random.SeedSequence or None
        Seed of the generator; the sequence depends only on it (one draw per call, in call order).
    """

    def __init__(self, V: int, seed: int | np.random.SeedSequence | None = 0) -> None:
        if int(V) < 1:
            raise ValueError(f"V must be >= 1, got {V}")
        self.V = int(V)
        self._rng = np.random.default_rng(seed)
        self._ones = np.ones(self.V)

    def __call__(self, k: int, t_s: float) -> np.ndarray:
        return self._rng.dirichlet(self._ones)

    def __repr__(self) -> str:
        return f"RandomAlpha(V={self.V})"


class ScriptedAlpha:
    """Piecewise-constant ``alpha(t)`` from breakpoints.

    Parameters
    ----------
    times_s : (R,) array_like
        Strictly increasing breakpoint times, s.
    values : (R, V) array_like
        Simplex point that holds from each breakpoint to the next.
    """

    def __init__(self, times_s: object, values: object) -> None:
        t = np.asarray(times_s, dtype=float).reshape(-1)
        vals = np.asarray(values, dtype=float)
        if vals.ndim != 2 or vals.shape[0] != t.shape[0] or t.shape[0] == 0:
            raise ValueError(f"scripted alpha needs R >= 1 times and an (R, V) table, got {t.shape} and "
                             f"{vals.shape}")
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("scripted alpha times must be finite and strictly increasing")
        self.V = int(vals.shape[1])
        self._t = t
        self._values = np.stack([_simplex_point(f"alpha row {i + 1}", row, self.V)
                                 for i, row in enumerate(vals)])

    @classmethod
    def from_file(cls, path: str | Path) -> ScriptedAlpha:
        """Read breakpoints from a text file (format in the module documentation)."""
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"cannot read alpha script {p}: {exc}") from None
        rows: list[list[float]] = []
        for lineno, line in enumerate(text.splitlines(), start=1):
            body = line.split("#", 1)[0].strip()
            if not body:
                continue
            try:
                rows.append([float(tok) for tok in re.split(r"[,\s]+", body) if tok])
            except ValueError:
                raise ValueError(f"{p}:{lineno}: expected numbers 't_s a_1 ... a_V', got {body!r}") from None
        if not rows:
            raise ValueError(f"alpha script {p} has no rows")
        width = {len(r) for r in rows}
        if len(width) != 1 or len(rows[0]) < 2:
            raise ValueError(f"alpha script {p}: every row needs the same number (>= 2) of columns")
        table = np.asarray(rows)
        return cls(table[:, 0], table[:, 1:])

    def __call__(self, k: int, t_s: float) -> np.ndarray:
        i = int(np.searchsorted(self._t, t_s + 1e-9, side="right")) - 1
        return self._values[max(i, 0)].copy()

    def __repr__(self) -> str:
        return f"ScriptedAlpha({self._t.shape[0]} rows, V={self.V})"


def parse_alpha(spec: str | AlphaSource, V: int, *,
                seed: int | np.random.SeedSequence | None = 0) -> AlphaSource:
    """Build an :class:`AlphaSource` from ``"fixed[:a1,...,aV]"``, ``"random"`` or ``"script:FILE"``.

    Parameters
    ----------
    spec : str or AlphaSource
        The specification; an :class:`AlphaSource` is checked for ``V`` and returned as is.
    V : int
        Number of vertices of the model.
    seed : int or SeedSequence or None
        Seed for ``"random"``.

    Raises
    ------
    ValueError
        Unknown form, wrong number of weights, a point off the simplex, or an unreadable script.
    """
    if isinstance(spec, AlphaSource) and not isinstance(spec, str):
        if int(spec.V) != V:
            raise ValueError(f"alpha source has V={spec.V}, the model has V={V}")
        return spec
    if not isinstance(spec, str):
        raise ValueError(f"alpha must be a string or an AlphaSource, got {type(spec).__name__}")
    kind, _, arg = spec.partition(":")
    kind = kind.strip().lower()
    if kind == "fixed":
        if not arg.strip():
            return FixedAlpha(np.full(V, 1.0 / V))
        try:
            values = [float(tok) for tok in arg.split(",")]
        except ValueError:
            raise ValueError(f"alpha 'fixed:' needs {V} comma-separated numbers, got {arg!r}") from None
        if any(not math.isfinite(v) for v in values):
            raise ValueError(f"alpha 'fixed:' weights must be finite, got {arg!r}")
        return FixedAlpha(_simplex_point("alpha 'fixed:'", values, V))
    if kind == "random" and not arg:
        return RandomAlpha(V, seed)
    if kind == "script" and arg:
        src = ScriptedAlpha.from_file(arg)
        if src.V != V:
            raise ValueError(f"alpha script {arg} has {src.V} weights per row, the model has V={V}")
        return src
    raise ValueError(f"alpha must be 'fixed[:a1,...,aV]', 'random' or 'script:FILE', got {spec!r}")
