"""MAVLink 2 for the vehicle: pymavlink's generated codec over the links of :mod:`mavwire`.

Every packet (a datagram, or one frame re-framed out of a byte stream) is parsed on its own (the codec's
buffer is reset after each), so a truncated or corrupt packet cannot poison the next one; bad framing, bad
CRC and anything the codec raises are counted as malformed and never reach the handlers. Outgoing messages
are packed with component id 1 (the autopilot: MAVSDK only accepts an autopilot from component 1), with a
sequence number per channel.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from mavwire import parse_packet, reset_parser

__all__ = ["MavlinkEndpoint", "RateLimiter"]

logger = logging.getLogger(__name__)

Address = tuple[str, int]


class RateLimiter:
    """Token bucket on the monotonic clock: at most ``burst`` events at once, ``rate_hz`` on average."""

    def __init__(self, rate_hz: float, burst: int) -> None:
        self.rate_hz = float(rate_hz)
        self.burst = float(burst)
        self._tokens = float(burst)
        self._t = time.monotonic()

    def allow(self) -> bool:
        """Take a token if one is available."""
        t = time.monotonic()
        self._tokens = min(self.burst, self._tokens + (t - self._t) * self.rate_hz)
        self._t = t
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False


class MavlinkEndpoint:
    """The vehicle's MAVLink 2 codec: decodes every packet of every link on its own, packs what is sent.

    Parameters
    ----------
    on_message : callable(msg, source)
        Called for every decoded message (not for bad data) with the packet's source (the link
        :class:`~mavwire.Channel` it came on); exceptions are counted and logged.
    counters : dict[str, int]
        Shared counters; this class updates ``rx_datagrams`` (packets: datagrams, or frames of a byte
        stream), ``rx_ok``, ``rx_malformed``, ``rx_unknown_msg``, ``rx_handler_errors``, ``tx_errors``.
    system_id : int
        MAVLink source system of what is sent.
    on_malformed : callable(reason) or None
        Told about every malformed packet (after counting).
    """

    def __init__(self, on_message: Callable[[Any, Any], None], counters: dict[str, int], *,
                 system_id: int, on_malformed: Callable[[str], None] | None = None) -> None:
        self._on_message = on_message
        self.counters = counters
        self._encoder = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self._decoder = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self._decoder.robust_parsing = True
        self._log_limit = RateLimiter(1.0, 5)
        self._on_malformed = on_malformed

    def packet_received(self, data: bytes, source: Any) -> None:
        """Decode one packet (a datagram, or one re-framed frame of a stream) and dispatch its messages."""
        self.counters["rx_datagrams"] += 1
        try:
            msgs = parse_packet(self._decoder, data)
            leftover = self._decoder.buf_len()
        except Exception as exc:  # the codec must never take the link down
            msgs, leftover = [], 0
            self._malformed(source, f"codec error: {exc!r}")
        finally:
            reset_parser(self._decoder)
        if leftover:
            self._malformed(source, f"{leftover} trailing/truncated bytes")
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self._malformed(source, getattr(msg, "reason", "bad data"))
                continue
            if msg.get_type() == "UNKNOWN" or msg.get_msgId() < 0:
                self.counters["rx_unknown_msg"] += 1
                continue
            self.counters["rx_ok"] += 1
            try:
                self._on_message(msg, source)
            except Exception:
                self.counters["rx_handler_errors"] += 1
                if self._log_limit.allow():
                    logger.exception("handling %s from %s failed", msg.get_type(), source)

    def _malformed(self, source: Any, why: str) -> None:
        self.counters["rx_malformed"] += 1
        if self._log_limit.allow():
            logger.warning("malformed packet from %s: %s", source, why)
        if self._on_malformed is not None:
            self._on_malformed(why)

    def pack(self, msg: Any, seq: int) -> bytes | None:
        """The bytes of ``msg`` with sequence number ``seq`` (0..255); None (counted) if it cannot pack."""
        self._encoder.seq = seq
        try:
            return msg.pack(self._encoder)
        except Exception:
            self.counters["tx_errors"] += 1
            if self._log_limit.allow():
                logger.exception("cannot pack %s", msg.get_type())
            return None

    @property
    def codec(self) -> mavlink.MAVLink:
        """The encoder (for ``*_encode`` helpers)."""
        return self._encoder
