"""MAVLink 2 over UDP: pymavlink's generated codec under a small :class:`asyncio.DatagramProtocol`.

Every datagram is parsed on its own (the codec's buffer is reset after each), so a truncated or corrupt
datagram cannot poison the next one; bad framing, bad CRC and anything the codec raises are counted as
malformed and never reach the transport. Outgoing messages are packed with component id 1 (the autopilot:
MAVSDK only accepts an autopilot from component 1) and dropped, counted, when the socket's send buffer backs
up.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["MavlinkEndpoint", "RateLimiter"]

logger = logging.getLogger(__name__)

Address = tuple[str, int]
_MAX_WRITE_BUFFER = 256 * 1024
_MAX_DATAGRAM = 65535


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


class MavlinkEndpoint(asyncio.DatagramProtocol):
    """One UDP socket speaking MAVLink 2 for the vehicle.

    Parameters
    ----------
    on_message : callable(msg, addr)
        Called for every decoded message (not for bad data); exceptions are counted and logged.
    counters : dict[str, int]
        Shared counters; this class updates ``rx_datagrams``, ``rx_ok``, ``rx_malformed``, ``rx_unknown_msg``,
        ``rx_handler_errors``, ``tx_messages``, ``tx_dropped``, ``tx_errors``.
    system_id : int
        MAVLink source system of what is sent.
    telemetry_to : (host, port) or None
        Fixed destination of telemetry (udpout); ``None``: send everything to whoever spoke last (udpin).
    on_malformed : callable(reason) or None
        Told about every malformed datagram (after counting).
    """

    def __init__(self, on_message: Callable[[Any, Address], None], counters: dict[str, int], *,
                 system_id: int, telemetry_to: Address | None,
                 on_malformed: Callable[[str], None] | None = None) -> None:
        self._on_message = on_message
        self.counters = counters
        self._encoder = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self._decoder = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self._decoder.robust_parsing = True
        self.telemetry_to = telemetry_to
        self.last_peer: Address | None = None
        self.transport: asyncio.DatagramTransport | None = None
        self._log_limit = RateLimiter(1.0, 5)
        self._on_malformed = on_malformed

    # --- asyncio.DatagramProtocol -----------------------------------------------------------------------
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def connection_lost(self, exc: Exception | None) -> None:
        self.transport = None

    def error_received(self, exc: Exception) -> None:
        # e.g. ICMP port unreachable while nobody listens yet: expected, not fatal.
        logger.debug("socket error (ignored): %s", exc)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self.counters["rx_datagrams"] += 1
        try:
            msgs = self._decoder.parse_buffer(data) or []
            leftover = self._decoder.buf_len()
        except Exception as exc:  # the codec must never take the transport down
            msgs, leftover = [], 0
            self._malformed(addr, f"codec error: {exc!r}")
        finally:
            self._reset_decoder()
        if leftover:
            self._malformed(addr, f"{leftover} trailing/truncated bytes")
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self._malformed(addr, getattr(msg, "reason", "bad data"))
                continue
            if msg.get_type() == "UNKNOWN" or msg.get_msgId() < 0:
                self.counters["rx_unknown_msg"] += 1
                continue
            self.counters["rx_ok"] += 1
            self.last_peer = (addr[0], addr[1])
            try:
                self._on_message(msg, self.last_peer)
            except Exception:
                self.counters["rx_handler_errors"] += 1
                if self._log_limit.allow():
                    logger.exception("handling %s from %s failed", msg.get_type(), addr)

    def _reset_decoder(self) -> None:
        dec = self._decoder
        dec.buf = bytearray()
        dec.buf_index = 0
        dec.expected_length = mavlink.HEADER_LEN_V1 + 2
        dec.have_prefix_error = False

    def _malformed(self, addr: Address, why: str) -> None:
        self.counters["rx_malformed"] += 1
        if self._log_limit.allow():
            logger.warning("malformed datagram from %s:%s: %s", addr[0], addr[1], why)
        if self._on_malformed is not None:
            self._on_malformed(why)

    # --- sending --------------------------------------------------------------------------------------
    def send(self, msg: Any, *, reply: bool = False) -> bool:
        """Pack and send ``msg``: telemetry to the telemetry destination, a reply to the last peer.

        Returns whether it went out (False with nobody to send to, a full buffer or a closed socket).
        """
        if self.telemetry_to is not None and not reply:
            dest = self.telemetry_to
        else:
            dest = self.last_peer if self.last_peer is not None else self.telemetry_to
        tr = self.transport
        if dest is None or tr is None or tr.is_closing():
            return False
        if tr.get_write_buffer_size() > _MAX_WRITE_BUFFER:
            self.counters["tx_dropped"] += 1
            return False
        try:
            buf = msg.pack(self._encoder)
        except Exception:
            self.counters["tx_errors"] += 1
            if self._log_limit.allow():
                logger.exception("cannot pack %s", msg.get_type())
            return False
        self._encoder.seq = (self._encoder.seq + 1) % 256
        tr.sendto(buf, dest)
        self.counters["tx_messages"] += 1
        return True

    @property
    def codec(self) -> mavlink.MAVLink:
        """The encoder (for ``*_encode`` helpers)."""
        return self._encoder
