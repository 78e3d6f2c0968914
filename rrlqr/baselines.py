"""Baselines for the comparison of Section V: the nominal LQR and three LMI state-feedback designs.

The LMI designs (:func:`quadratic_stabilization`, :func:`extended_lmi`, :func:`hinf_extended`) and the
quadratic-stability certificate (:func:`quadratic_certificate`) need the optional ``lmi`` extra (cvxpy with
the Clarabel solver); without it they raise :class:`MissingExtraError`. Importing this module does not need
cvxpy. Every design returns a :class:`BaselineResult` (infeasibility is a ``status``, not an exception);
:func:`designer` and :func:`certifier` adapt them to :func:`rrlqr.robustness_margin`'s ``design_fn`` and
``stability`` arguments. The formulations and their sources are documented in each function.

Examples
--------
>>> from rrlqr import examples
>>> from rrlqr.baselines import lqr_nominal
>>> ex = examples.paper1()
>>> lqr_nominal(ex.model, ex.weights).K.shape
(1, 4)
"""

from ._baselines import (
    BaselineResult,
    CertificateResult,
    MissingExtraError,
    Solver,
    Status,
    certifier,
    designer,
    extended_lmi,
    hinf_extended,
    lqr_nominal,
    quadratic_certificate,
    quadratic_stabilization,
)

__all__ = [
    "BaselineResult",
    "CertificateResult",
    "MissingExtraError",
    "Solver",
    "Status",
    "certifier",
    "designer",
    "extended_lmi",
    "hinf_extended",
    "lqr_nominal",
    "quadratic_certificate",
    "quadratic_stabilization",
]
