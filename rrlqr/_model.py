"""Polytopic models, eqs. (1)-(3) of the paper, and the weights of the cost (4).

``x_{k+1} = (F0 + sum_i alpha_i F_i) x_k + (G0 + sum_i alpha_i G_i) u_k`` with ``alpha`` on the unit simplex.
:func:`PolytopicModel.step` is the one function that advances this system; the Monte Carlo study and the mock
vehicle both call it, so the physics they fly is the physics the gains were designed for.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._validation import as_matrix, as_positive_scalar, as_vertex_stack, read_only

__all__ = ["PolytopicModel", "TimeVaryingModel", "Weights", "check_same_shape"]


@dataclass(frozen=True, eq=False)
class PolytopicModel:
    """A discrete-time linear model whose uncertainty lies in a polytope, eqs. (1)-(2).

    Parameters
    ----------
    F0 : (n, n) array_like
        Nominal state matrix.
    G0 : (n, m) array_like
        Nominal input matrix.
    F : sequence of V (n, n) array_like
        Vertex perturbations ``F_i`` of the state matrix (V >= 1).
    G : sequence of V (n, m) array_like
        Vertex perturbations ``G_i`` of the input matrix.
    dt : float, optional
        Sample time in seconds (informative; the core is discrete-time). Default 1.0.
    name : str, optional
        A label carried into exported gain files.

    Notes
    -----
    All arrays are stored as read-only float64; ``F`` and ``G`` as stacks of shape ``(V, n, n)`` and
    ``(V, n, m)``.

    Examples
    --------
    >>> import numpy as np
    >>> m = PolytopicModel(np.eye(2), np.ones((2, 1)), [0.1 * np.eye(2)], [np.zeros((2, 1))], dt=0.1)
    >>> m.n, m.m, m.V
    (2, 1, 1)
    """

    F0: np.ndarray
    G0: np.ndarray
    F: np.ndarray
    G: np.ndarray
    dt: float = 1.0
    name: str = field(default="model")

    def __post_init__(self) -> None:
        F0 = as_matrix("F0", self.F0)
        if F0.ndim != 2 or F0.shape[0] != F0.shape[1] or F0.shape[0] == 0:
            raise ValueError(f"F0 must be a square (n, n) matrix with n >= 1, got shape {F0.shape}")
        n = F0.shape[0]
        G0 = as_matrix("G0", self.G0)
        if G0.ndim == 1 and G0.shape[0] == n:
            G0 = G0.reshape(n, 1)
        if G0.ndim != 2 or G0.shape[0] != n or G0.shape[1] == 0:
            raise ValueError(f"G0 must have shape ({n}, m) with m >= 1, got shape {G0.shape}")
        m = G0.shape[1]
        F = as_vertex_stack("F", self.F, shape=(n, n))
        G = as_vertex_stack("G", [np.reshape(g, (n, 1)) if np.ndim(g) == 1 and m == 1 else g for g in self.G],
                            shape=(n, m))
        if F.shape[0] != G.shape[0]:
            raise ValueError("F and G must list the same number of vertices, "
                             f"got {F.shape[0]} and {G.shape[0]}")
        dt = as_positive_scalar("dt", self.dt)
        for key, val in (("F0", F0), ("G0", G0), ("F", F), ("G", G)):
            object.__setattr__(self, key, read_only(val))
        object.__setattr__(self, "dt", dt)

    # --- sizes -----------------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of states."""
        return self.F0.shape[0]

    @property
    def m(self) -> int:
        """Number of inputs."""
        return self.G0.shape[1]

    @property
    def V(self) -> int:
        """Number of polytope vertices."""
        return self.F.shape[0]

    # --- derived models --------------------------------------------------------------------------------
    def scaled(self, rho: float) -> PolytopicModel:
        """The model with vertices ``(rho F_i, G_i)``, as in the paper's margin search (Section V)."""
        rho = float(rho)
        return PolytopicModel(self.F0, self.G0, rho * self.F, self.G, dt=self.dt, name=self.name)

    def nominal(self) -> PolytopicModel:
        """The model with every vertex perturbation set to zero."""
        return PolytopicModel(self.F0, self.G0, np.zeros_like(self.F[:1]), np.zeros_like(self.G[:1]),
                              dt=self.dt, name=self.name)

    # --- evaluation ------------------------------------------------------------------------------------
    def matrices(self, alpha: Any) -> tuple[np.ndarray, np.ndarray]:
        """State and input matrices at simplex points ``alpha``.

        Parameters
        ----------
        alpha : (..., V) array_like
            Convex weights (not checked to lie on the simplex: scripted values are allowed).

        Returns
        -------
        F, G : (..., n, n) and (..., n, m) ndarray
            ``F0 + sum_i alpha_i F_i`` and ``G0 + sum_i alpha_i G_i``.
        """
        a = np.asarray(alpha, dtype=float)
        if a.shape[-1:] != (self.V,):
            raise ValueError(f"alpha must have last dimension V={self.V}, got shape {a.shape}")
        return (self.F0 + np.tensordot(a, self.F, axes=(-1, 0)),
                self.G0 + np.tensordot(a, self.G, axes=(-1, 0)))

    def step(self, x: np.ndarray, u: np.ndarray, alpha: np.ndarray) -> np.ndarray:
        """Advance the uncertain system one sample, eq. (1), for a batch of states.

        Parameters
        ----------
        x : (..., n) ndarray
            States.
        u : (..., m) ndarray
            Inputs.
        alpha : (..., V) ndarray
            Simplex weights, one row per state in the batch (broadcasting allowed).

        Returns
        -------
        (..., n) ndarray
            ``x_{k+1}``. Computed as ``F0 x + G0 u + sum_i alpha_i (F_i x + G_i u)``, every vertex in one
            product, so that the cost is linear in V and independent of the batch layout.
        """
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        a = np.asarray(alpha, dtype=float)
        FT, GT = self._stacked_transposed
        per = x @ FT + u @ GT  # (..., (V + 1) n): F0 x + G0 u, then F_i x + G_i u of every vertex
        if per.ndim == 1 and a.ndim == 1:  # one state (a simulated vehicle's step): the same sums, 1-D
            per = per.reshape(self.V + 1, self.n)
            return per[0] + a.dot(per[1:])
        per = per.reshape(*per.shape[:-1], self.V + 1, self.n)
        return per[..., 0, :] + (a[..., None, :] @ per[..., 1:, :])[..., 0, :]

    @functools.cached_property
    def _stacked_transposed(self) -> tuple[np.ndarray, np.ndarray]:
        """``[F0; F_1; ...; F_V]^T`` (n, (V + 1) n) and ``[G0; G_1; ...; G_V]^T`` (m, (V + 1) n), read-only:
        :meth:`step`'s products with every vertex at once (built on first use; the model is immutable)."""
        n, m, V = self.n, self.m, self.V
        F = np.concatenate((self.F0[None], self.F)).reshape((V + 1) * n, n)
        G = np.concatenate((self.G0[None], self.G)).reshape((V + 1) * n, m)
        return read_only(np.ascontiguousarray(F.T)), read_only(np.ascontiguousarray(G.T))

    def closed_loop(self, K: Any, alpha: Any) -> np.ndarray:
        """Closed-loop matrices ``F(alpha) + G(alpha) K`` for ``u = K x``, shape ``(..., n, n)``."""
        K = as_matrix("K", K, shape=(self.m, self.n))
        Fa, Ga = self.matrices(alpha)
        return Fa + Ga @ K

    def vertex_closed_loops(self, K: Any) -> np.ndarray:
        """Closed-loop matrices at the V vertices (alpha = e_i), shape ``(V, n, n)``."""
        return self.closed_loop(K, np.eye(self.V))


def check_same_shape(models: Sequence[Any], name: str) -> None:
    """``ValueError`` (naming ``name[i]``) unless every item is a :class:`PolytopicModel` with the first
    one's ``(n, m, V)``."""
    for i, mk in enumerate(models):
        if not isinstance(mk, PolytopicModel):
            raise ValueError(f"{name}[{i}] must be a PolytopicModel, got {type(mk).__name__}")
        if (mk.n, mk.m, mk.V) != (models[0].n, models[0].m, models[0].V):
            raise ValueError(f"{name}[{i}] has (n, m, V) = {(mk.n, mk.m, mk.V)}, expected "
                             f"{(models[0].n, models[0].m, models[0].V)} as {name}[0]")


@dataclass(frozen=True, eq=False)
class TimeVaryingModel:
    """One :class:`PolytopicModel` per step ``k = 0..N-1`` of a finite horizon (all with the same n, m, V)."""

    models: tuple[PolytopicModel, ...]

    def __post_init__(self) -> None:
        models = tuple(self.models)
        if not models:
            raise ValueError("TimeVaryingModel needs at least one step")
        check_same_shape(models, "models")
        object.__setattr__(self, "models", models)

    @classmethod
    def constant(cls, model: PolytopicModel, horizon: int) -> TimeVaryingModel:
        """The same model repeated over ``horizon`` steps."""
        if int(horizon) < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        return cls((model,) * int(horizon))

    @property
    def horizon(self) -> int:
        """Number of steps N."""
        return len(self.models)

    def __getitem__(self, k: int) -> PolytopicModel:
        return self.models[k]


@dataclass(frozen=True, eq=False)
class Weights:
    """Weights of the cost (4): state ``Q (n, n)``, input ``R (m, m)``, terminal ``P0 (n, n)``.

    The paper's examples call the terminal weight ``P0`` (the value the backward recursion starts from);
    in eq. (4) it is ``P_N``. All three must be symmetric positive definite.
    """

    Q: np.ndarray
    R: np.ndarray
    P0: np.ndarray

    def __post_init__(self) -> None:
        Q = as_matrix("Q", self.Q, pd=True)
        R = as_matrix("R", np.atleast_2d(np.asarray(self.R, dtype=float)) if np.ndim(self.R) == 0 else self.R,
                      pd=True)
        P0 = as_matrix("P0", self.P0, shape=Q.shape, pd=True)
        for key, val in (("Q", Q), ("R", R), ("P0", P0)):
            object.__setattr__(self, key, read_only(val))

    @classmethod
    def identity(cls, n: int, m: int) -> Weights:
        """``Q = I_n``, ``R = I_m``, ``P0 = I_n``."""
        return cls(np.eye(n), np.eye(m), np.eye(n))

    def check_sizes(self, n: int, m: int) -> None:
        """Raise ``ValueError`` unless ``Q`` and ``P0`` are ``(n, n)`` and ``R`` is ``(m, m)``."""
        if self.Q.shape != (n, n):
            raise ValueError(f"Q must have shape ({n}, {n}), got {self.Q.shape}")
        if self.P0.shape != (n, n):
            raise ValueError(f"P0 must have shape ({n}, {n}), got {self.P0.shape}")
        if self.R.shape != (m, m):
            raise ValueError(f"R must have shape ({m}, {m}), got {self.R.shape}")

