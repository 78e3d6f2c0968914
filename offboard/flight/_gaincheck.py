"""The check every gain passes before it may fly: Schur stable over the polytope, and the required margins.

:func:`check_gain` is the one rule of ``offboard fly`` (the tracking gain) and ``offboard excite`` (the
position hold of the excitation), and of any Python user flying a :class:`offboard.Flight`: it computes the
margins (:func:`rrlqr.stability_margins`), refuses with :class:`rrlqr.UnsafeGainError` (one line: what fails,
where) a gain that fails :func:`rrlqr.require_margins`, and says what the numbers do not: a polytope that
declares no uncertainty (one model, or vertices that are all the same) makes the margins those of the
nominal model only, and a gain whose position feedback is much weaker than the nominal LQR's
(:func:`rrlqr.feedback_warnings`) flies on its feed-forward.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from rrlqr import (
    DEFAULT_REQUIREMENTS,
    MarginRequirements,
    PolytopicModel,
    StabilityMargins,
    UnsafeGainError,
    feedback_warnings,
    require_margins,
    search_bounds,
    stability_margins,
)
from rrlqr.vehicles import VehicleModel

__all__ = ["GainCheck", "check_gain", "declares_uncertainty", "worst_margins"]

#: Extra control periods of delay and input-gain factor the check looks up to (at least: up to the
#: requirement when it asks for more, :func:`rrlqr.search_bounds`).
_DELAY_STEPS = 10
_MAX_GAIN = 10.0


def declares_uncertainty(model: PolytopicModel, *, rtol: float = 1e-12) -> bool:
    """Whether the polytope holds more than one model: ``V >= 2`` and two vertices differ.

    With ``V = 1``, or every vertex the same (every perturbation ``F_i, G_i`` zero, say), margins over the
    polytope are those of one model: robust to nothing.

    Parameters
    ----------
    model : PolytopicModel
    rtol : float
        Vertices closer than ``rtol`` times the largest entry of ``F0``, ``G0`` (at least 1) are the same.
    """
    if model.V < 2:
        return False
    scale = rtol * max(1.0, float(np.abs(model.F0).max()), float(np.abs(model.G0).max()))
    return bool(np.abs(model.F - model.F[0]).max() > scale or np.abs(model.G - model.G[0]).max() > scale)


def worst_margins(margins: list[StabilityMargins]) -> StabilityMargins:
    """The worst case of the margins of several gains a controller switches between (same model).

    An unstable one, if any (the largest radius); else the largest radius and peaks, the intersection of
    the gain intervals and the smallest delay margin: what every one of them survives.
    """
    if not margins:
        raise ValueError("no margins to combine")
    worst = max(margins, key=lambda m: m.spectral_radius)
    if len(margins) == 1 or not worst.stable:
        return worst
    return StabilityMargins(worst.spectral_radius, worst.worst_alpha,
                            max(m.gain_margin_low for m in margins), min(m.gain_margin_high for m in margins),
                            min(m.delay_margin_steps for m in margins),
                            min(m.max_delay_steps for m in margins),
                            max(m.sensitivity_peak for m in margins),
                            max(m.complementary_peak for m in margins), worst.dt,
                            min(m.max_gain for m in margins))


def _requirement_text(r: MarginRequirements) -> str:
    text = f"gain margin >= {r.gain_margin:g}, delay margin >= {r.delay_margin_steps} period(s)"
    return text + (f", sensitivity peak <= {r.sensitivity_peak:g}" if r.sensitivity_peak is not None else "")


@dataclass(frozen=True, eq=False)
class GainCheck:
    """What :func:`check_gain` found.

    Attributes
    ----------
    margins : StabilityMargins
        The margins over the polytope (the worst case over the gains checked).
    requirements : MarginRequirements
    failures : tuple of str
        What fails against ``requirements`` (empty: the gain may fly).
    overridden : bool
        The gain fails and was let through (``allow_unsafe``).
    uncertain : bool
        The polytope declares uncertainty (:func:`declares_uncertainty`).
    vertices : int
        ``V`` of the polytope.
    covers : str or None
        What the polytope covers, as its model file says (``identification.polytope``), if it says.
    warnings : tuple of str
        Lines for the user: a polytope without uncertainty, weak position feedback.
    """

    margins: StabilityMargins
    requirements: MarginRequirements
    failures: tuple[str, ...]
    overridden: bool
    uncertain: bool
    vertices: int
    covers: str | None
    warnings: tuple[str, ...]

    @property
    def passed(self) -> bool:
        """Nothing fails."""
        return not self.failures

    def polytope_text(self) -> str:
        """The polytope in words: what the margins are robust to."""
        if not self.uncertain:
            what = "a single model" if self.vertices == 1 else f"{self.vertices} identical vertices"
            text = f"{what} (no uncertainty declared): stable on the nominal model only, robust to nothing"
        else:
            text = f"{self.vertices} vertices; stability and margins checked on every vertex and sample"
        return text + (f"; it covers: {self.covers}" if self.covers else "")

    def safety_text(self) -> str:
        """``passed (...)`` with the requirements, or ``OVERRIDDEN ...`` with what fails."""
        if self.passed:
            return f"passed ({_requirement_text(self.requirements)})"
        return "OVERRIDDEN (an unsafe gain allowed): " + "; ".join(self.failures)

    def lines(self) -> list[str]:
        """``name: text`` lines for a summary: margins, polytope, safety check."""
        return [f"margins: {self.margins.describe()}", f"polytope: {self.polytope_text()}",
                f"safety check: {self.safety_text()}"]

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly record: the margins, the requirements, what fails, the polytope.

        A margin that does not exist (``nan``, ``inf``: the loop is not stable) is ``None``.
        """
        r = self.requirements
        numbers = {k: (v if not isinstance(v, float) or math.isfinite(v) else None)
                   for k, v in self.margins.as_dict().items()}
        return {**numbers, "worst_point": self.margins.worst_point,
                "describe": self.margins.describe(),
                "requirements": {"gain_margin": r.gain_margin, "delay_margin_steps": r.delay_margin_steps,
                                 "sensitivity_peak": r.sensitivity_peak},
                "failures": list(self.failures), "passed": self.passed, "overridden": self.overridden,
                "polytope": {"vertices": self.vertices, "uncertain": self.uncertain, "covers": self.covers,
                             "text": self.polytope_text()}}


def check_gain(vehicle: VehicleModel, K: Any, *, requirements: MarginRequirements = DEFAULT_REQUIREMENTS,
               weights: Any = None, mu: float | None = None, what: str = "the gain",
               allow_unsafe: bool = False, covers: str | None = None, points: int = 201) -> GainCheck:
    """The check a gain passes before it flies on ``vehicle``: raises :class:`rrlqr.UnsafeGainError` or
    returns the margins and the warnings.

    Parameters
    ----------
    vehicle : VehicleModel
        The model the gain flies on (its polytope, layout and ``dt``).
    K : (m, n) array_like, or mapping of str to (m, n) array_like
        The gain ``u = K x`` (setpoints in m/s, rad/s per tracking error in the layout's units), or the
        gains a controller switches between, by name (the margins are the worst case over them; the
        refusal names the first that fails).
    requirements : MarginRequirements
        What the margins must reach (:data:`rrlqr.DEFAULT_REQUIREMENTS`).
    weights : rrlqr.Weights, optional
        The weights the gain was designed with: with them, weak position feedback against the nominal LQR is
        warned about (:func:`rrlqr.feedback_warnings`); without, nothing is said about it.
    mu : float, optional
        The design's penalty (named in that warning).
    what : str
        How the refusal names the gain.
    allow_unsafe : bool
        Let a failing gain through (fault testing): no exception; ``overridden`` says so.
    covers : str, optional
        What the polytope covers (from the model file), repeated in the polytope's description.
    points : int
        Simplex sampling density (:func:`rrlqr.simplex_samples`); the vertices are always included.

    Returns
    -------
    GainCheck

    Raises
    ------
    rrlqr.UnsafeGainError
        One line: ``"<what> may not fly: ..."``, the worst vertex and its spectral radius for an unstable
        loop, else each margin below its requirement.
    """
    model = vehicle.model
    gains = dict(K) if isinstance(K, Mapping) else {"": K}
    if not gains:
        raise ValueError("no gain to check")
    options = {"points": int(points),
               **search_bounds(requirements, max_delay_steps=_DELAY_STEPS, max_gain=_MAX_GAIN)}
    found = []
    for name, gain in gains.items():
        label = f"{what} ({name})" if name else what
        try:
            found.append(require_margins(model, gain, requirements, what=label, **options))
        except UnsafeGainError:
            if not allow_unsafe:
                raise
            found.append(stability_margins(model, gain, **options))
    margins = worst_margins(found)
    failures = tuple(margins.failures(requirements))
    check = GainCheck(margins, requirements, failures, bool(failures), declares_uncertainty(model), model.V,
                      covers or None, ())
    warnings = []
    if not check.uncertain:
        what_model = "a single model" if model.V == 1 else f"{model.V} identical vertices"
        warnings.append(f"model {vehicle.name!r} declares no uncertainty ({what_model}): the gain is stable "
                        "on the nominal model only, robust to nothing, and its margins say nothing about "
                        "another vehicle or another day; identify a polytope from several flights (offboard "
                        "identify) or declare one")
    if weights is not None and "" in gains:
        mu_ok = mu is not None and math.isfinite(mu)
        warnings.extend(feedback_warnings(model, weights, gains[""], vehicle.layout.states,
                                          vehicle.layout.inputs, mu=mu if mu_ok else None))
    return replace(check, warnings=tuple(warnings))
