"""rrlqr: robust recursive regulator for discrete-time systems with polytopic uncertainty.

Implements Bueno, Rocha and Terra, "Robust Recursive Regulator for Systems Subject to Polytopic
Uncertainties", IEEE Access, 2021: Lemma 3 (block form), Theorem 1 (closed form) and Theorem 2 (DARE).
The core is pure numpy/scipy.

Public surface
--------------
* Models and weights: :class:`PolytopicModel`, :class:`TimeVaryingModel`, :class:`Weights`; the paper's
  examples in :mod:`rrlqr.examples`; vehicle models with their state layout in :mod:`rrlqr.vehicles`.
* Design: :func:`design` (infinite horizon), :func:`design_many` (many infinite-horizon designs at once,
  vectorised), :func:`finite_horizon`, :func:`block_step`, :func:`closed_step`, :func:`riccati_map`,
  :func:`nominal_lqr`; results :class:`RegulatorResult`, :class:`BatchResult`, :class:`HorizonResult`;
  :class:`ConvergenceError`, :class:`BatchConvergenceError`.
* Analysis: :func:`spectral_radius`, :func:`polytope_eigenvalues`, :func:`simplex_samples`,
  :func:`robustness_margin` (:class:`MarginResult`); the margins of one gain over the polytope (gain, delay,
  sensitivity peaks) :func:`stability_margins` (:class:`StabilityMargins`), the rule every tool applies
  before a gain flies :func:`require_margins` (:class:`MarginRequirements`, :data:`DEFAULT_REQUIREMENTS`,
  :class:`UnsafeGainError`; :func:`search_bounds` for searches that reach a requirement), what the
  tuner aims for :func:`tuning_requirements`
  (:data:`TUNING_DELAY_S`), :func:`position_gains` and :func:`feedback_warnings` (a position
  feedback much weaker than the nominal LQR's).
* Files: :func:`load_model_file` (:class:`ModelFile`), :func:`load_gain` (:class:`GainFile`),
  :func:`model_digest`, :func:`read_mapping` (the table of any JSON/TOML file),
  :func:`check_gain_for_model` (one gain/model compatibility rule for every tool);
  :data:`DEFAULT_MU`, :data:`DEFAULT_BETA`, :data:`DEFAULT_FORM` for model files that leave them out.
* Studies (sub-modules, imported on first use): :mod:`rrlqr.baselines` (LMI designs, the ``lmi`` extra),
  :mod:`rrlqr.montecarlo` (the Table 2 study), :mod:`rrlqr.tuning` (the knobs of a design chosen by
  tracking on the polytope under the margins, ``rrlqr tune``). Input checks shared with the other rooms:
  :mod:`rrlqr.validation`.
"""

import importlib
import warnings

from . import examples, vehicles
from ._batch import BatchConvergenceError, BatchResult, design_many
from ._io import (
    DEFAULT_BETA,
    DEFAULT_FORM,
    DEFAULT_MU,
    GainFile,
    ModelFile,
    check_gain_for_model,
    load_gain,
    load_model_file,
    model_digest,
    read_mapping,
)
from ._margins import (
    DEFAULT_REQUIREMENTS,
    TUNING_DELAY_S,
    MarginRequirements,
    StabilityMargins,
    UnsafeGainError,
    feedback_warnings,
    position_gains,
    require_margins,
    search_bounds,
    stability_margins,
    tuning_requirements,
)
from ._model import PolytopicModel, TimeVaryingModel, Weights
from ._riccati import (
    ConvergenceError,
    HorizonResult,
    RegulatorResult,
    block_step,
    closed_step,
    design,
    finite_horizon,
    nominal_lqr,
    riccati_map,
)
from ._stability import (
    MarginResult,
    polytope_eigenvalues,
    robustness_margin,
    simplex_samples,
    spectral_radius,
)

__all__ = [
    "DEFAULT_BETA",
    "DEFAULT_FORM",
    "DEFAULT_MU",
    "DEFAULT_REQUIREMENTS",
    "TUNING_DELAY_S",
    "BatchConvergenceError",
    "BatchResult",
    "ConvergenceError",
    "GainFile",
    "HorizonResult",
    "MarginRequirements",
    "MarginResult",
    "ModelFile",
    "PolytopicModel",
    "RegulatorResult",
    "StabilityMargins",
    "TimeVaryingModel",
    "UnsafeGainError",
    "Weights",
    "baselines",
    "block_step",
    "check_gain_for_model",
    "closed_step",
    "design",
    "design_many",
    "examples",
    "feedback_warnings",
    "finite_horizon",
    "load_gain",
    "load_model_file",
    "model_digest",
    "montecarlo",
    "nominal_lqr",
    "polytope_eigenvalues",
    "position_gains",
    "read_mapping",
    "require_margins",
    "riccati_map",
    "robustness_margin",
    "search_bounds",
    "simplex_samples",
    "spectral_radius",
    "stability_margins",
    "tuning",
    "tuning_requirements",
    "validation",
    "vehicles",
]

_SUBMODULES = ("baselines", "montecarlo", "tuning", "validation")


def __getattr__(name: str):
    if name in _SUBMODULES:  # the studies pull in more code (trajectories, and cvxpy when used): on demand
        return importlib.import_module(f"{__name__}.{name}")
    if name == "as_positive_scalar":  # moved to rrlqr.validation; kept importable for older callers
        warnings.warn("rrlqr.as_positive_scalar is internal here: import it from rrlqr.validation",
                      DeprecationWarning, stacklevel=2)
        from .validation import as_positive_scalar

        return as_positive_scalar
    raise AttributeError(f"module 'rrlqr' has no attribute {name!r}")
