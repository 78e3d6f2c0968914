"""Message intervals: MAV_CMD_SET_MESSAGE_INTERVAL and MESSAGE_INTERVAL as both sides read them.

A ground station asks for a stream with MAV_CMD_SET_MESSAGE_INTERVAL: ``param1`` the message id, ``param2``
the interval in microseconds, ``-1`` to stop the stream and ``0`` for the vehicle's default. The vehicle
reports an interval in MESSAGE_INTERVAL.``interval_us``, ``-1`` for a stream that is off (common.xml).
"""

from __future__ import annotations

__all__ = ["interval_from_request", "interval_us", "reported_interval_us"]


def interval_us(rate_hz: float) -> float:
    """MAV_CMD_SET_MESSAGE_INTERVAL ``param2`` for a stream at ``rate_hz`` (Hz): ``1e6 / rate_hz``, us.

    >>> interval_us(100.0)
    10000.0
    """
    return 1e6 / float(rate_hz)


def interval_from_request(param_us: float, *, default_s: float, min_s: float) -> float:
    """The interval a vehicle applies for a request's ``param2`` (us), s; 0 for a stream turned off.

    Parameters
    ----------
    param_us : float
        ``0``: the vehicle's default; below 0: off; otherwise the interval in microseconds.
    default_s : float
        The stream's default interval, s (0 for a stream that is off by default).
    min_s : float
        The shortest interval the vehicle streams at, s (a faster request gets this).

    >>> interval_from_request(-1, default_s=0.02, min_s=0.004), interval_from_request(1000, default_s=0.02,
    ...                                                                                min_s=0.004)
    (0.0, 0.004)
    """
    if param_us == 0:
        return default_s
    if param_us < 0:
        return 0.0
    return max(param_us * 1e-6, min_s)


def reported_interval_us(interval_s: float) -> int:
    """MESSAGE_INTERVAL ``interval_us`` for a stream at ``interval_s`` (s; 0: off, reported as -1)."""
    return round(interval_s * 1e6) if interval_s > 0 else -1
