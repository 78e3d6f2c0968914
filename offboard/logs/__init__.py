"""Flight-log readers (our CSV logs, MAVLink tlogs, PX4 ULog) and the tlog writer: I/O at the vehicle edge.

Every reader returns one record type, :class:`rrlqr.identify.FlightSeries`, that
:func:`rrlqr.identify.identify` fits; :func:`read_log` picks the reader by the file's suffix. What each
reader takes from its log: :mod:`offboard.logs._readers`. The CSV's columns are the flight's
(:data:`offboard.LOG_COLUMNS`).
"""

from ._readers import (
    MIN_INTACT_FRACTION,
    MissingExtraError,
    TlogWriter,
    csv_damage,
    read_csv_log,
    read_log,
    read_tlog,
    read_ulog,
)

__all__ = ["MIN_INTACT_FRACTION", "MissingExtraError", "TlogWriter", "csv_damage", "read_csv_log", "read_log",
           "read_tlog", "read_ulog"]
