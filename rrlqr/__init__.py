"""rrlqr: robust recursive regulator for discrete-time systems with polytopic uncertainty.

Implements Bueno, Rocha and Terra, "Robust Recursive Regulator for Systems Subject to Polytopic
Uncertainties", IEEE Access, 2021: Lemma 3 (block form), Theorem 1 (closed form) and Theorem 2 (DARE).
The core is pure numpy/scipy.
"""

from . import examples
from ._io import GainFile, ModelFile, load_gain, load_model_file, model_digest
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
from ._stability import MarginResult, polytope_eigenvalues, robustness_margin, spectral_radius
from ._validation import as_positive_scalar

__all__ = [
    "ConvergenceError",
    "GainFile",
    "HorizonResult",
    "MarginResult",
    "ModelFile",
    "PolytopicModel",
    "RegulatorResult",
    "TimeVaryingModel",
    "Weights",
    "as_positive_scalar",
    "block_step",
    "closed_step",
    "design",
    "examples",
    "finite_horizon",
    "load_gain",
    "load_model_file",
    "model_digest",
    "nominal_lqr",
    "polytope_eigenvalues",
    "riccati_map",
    "robustness_margin",
    "spectral_radius",
]
