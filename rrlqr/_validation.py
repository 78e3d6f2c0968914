"""One place where user input becomes validated float arrays.

Every public entry point of the core converts its matrices here, so that an error message always names the
argument, the expected shape and what was found.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["as_matrix", "as_positive_scalar", "as_vertex_stack", "read_only"]


def read_only(a: np.ndarray) -> np.ndarray:
    """Return ``a`` with its write flag cleared (a view, no copy when ``a`` owns its data)."""
    a.flags.writeable = False
    return a


def _shape_str(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("*" if s is None else str(s) for s in shape) + (",)" if len(shape) == 1 else ")")


def as_matrix(
    name: str,
    value: Any,
    *,
    shape: tuple[int | None, ...] | None = None,
    symmetric: bool = False,
    pd: bool = False,
    psd: bool = False,
) -> np.ndarray:
    """Convert ``value`` to a finite float64 array, checking shape, symmetry and definiteness.

    Parameters
    ----------
    name : str
        Argument name used in error messages.
    value : array_like
        The value to convert. Ragged nested lists are rejected.
    shape : tuple of int or None, optional
        Expected shape; ``None`` entries match any size.
    symmetric : bool
        Require symmetry up to a relative tolerance (as SciPy's ARE validators do), then symmetrize.
    pd, psd : bool
        Require positive definiteness (Cholesky succeeds) or semi-definiteness (eigenvalues >= -tol).

    Returns
    -------
    numpy.ndarray
        A new float64 array.

    Raises
    ------
    ValueError
        With a one-line message naming ``name`` and the problem.
    """
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric matrix (list of equal-length rows): {exc}") from None
    if a.dtype == object:  # pragma: no cover - np.array(dtype=float) raises first
        raise ValueError(f"{name} must be a numeric matrix")
    if shape is not None and (a.ndim != len(shape)
                              or any(s is not None and s != f for s, f in zip(shape, a.shape, strict=False))):
        raise ValueError(f"{name} must have shape {_shape_str(shape)}, got {_shape_str(a.shape)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (found NaN or inf)")
    if symmetric or pd or psd:
        if a.ndim != 2 or a.shape[0] != a.shape[1]:
            raise ValueError(f"{name} must be square, got shape {_shape_str(a.shape)}")
        scale = max(float(np.abs(a).max(initial=0.0)), np.finfo(float).tiny)
        if np.abs(a - a.T).max(initial=0.0) > 100 * np.finfo(float).eps * scale:
            raise ValueError(f"{name} must be symmetric")
        a = 0.5 * (a + a.T)
        if pd:
            try:
                np.linalg.cholesky(a)
            except np.linalg.LinAlgError:
                raise ValueError(f"{name} must be positive definite") from None
        elif psd and a.size and np.linalg.eigvalsh(a).min() < -1e-12 * scale:
            raise ValueError(f"{name} must be positive semi-definite")
    return a


def as_vertex_stack(name: str, value: Any, *, shape: tuple[int, int]) -> np.ndarray:
    """Convert a sequence of vertex matrices to a ``(V, *shape)`` float array, ``V >= 1``."""
    try:
        items = list(value)
    except TypeError:
        raise ValueError(f"{name} must be a list of matrices of shape {_shape_str(shape)}") from None
    if not items:
        raise ValueError(f"{name} must hold at least one vertex matrix")
    mats = [as_matrix(f"{name}[{i}]", v, shape=shape) for i, v in enumerate(items)]
    return np.stack(mats)


#: Refused where a number is asked for, although ``float()`` takes them.
_NOT_NUMBERS = (bool, str, bytes)


def as_positive_scalar(name: str, value: Any, *, greater_than: float = 0.0) -> float:
    """A finite number strictly greater than ``greater_than``, as float; ``ValueError`` naming ``name``.

    Booleans and strings are refused (``True`` is not a time constant, ``"1"`` is not a number).
    """
    if not isinstance(value, _NOT_NUMBERS):
        try:
            x = float(value)
        except (TypeError, ValueError):
            pass
        else:
            if math.isfinite(x) and x > greater_than:
                return x
    raise ValueError(f"{name} must be a finite number > {greater_than:g}, got {value!r}")
