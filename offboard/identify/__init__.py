"""Identification from flight: the excitation flown by ``offboard excite``, and ``offboard identify``.

Owns the excitation (:class:`ExcitationController`: per-axis chirp, PRBS or steps around a hover point, kept
in a box by a gentle position hold; :mod:`offboard.identify._excite`) and the two commands' work once their
options are parsed (:func:`run_excite`, :func:`run_identify`, :func:`plot_identification`;
:mod:`offboard.identify._commands`): the excitation flown through :class:`offboard.Flight` with every safety
rule of ``offboard fly``, and flight logs (:mod:`offboard.logs`) turned into a model file by
:func:`rrlqr.identify.identify`. Their command lines: :mod:`offboard.identify.cli`.
"""

from ._commands import plot_identification, run_excite, run_identify
from ._excite import AXIS_NAMES, ExcitationController, excitation_signal, parse_axes

__all__ = ["AXIS_NAMES", "ExcitationController", "excitation_signal", "parse_axes", "plot_identification",
           "run_excite", "run_identify"]
