"""The link layer both sides use: MAVLink bytes over UDP, TCP, serial ports and in-process pairs.

The mock vehicle (:class:`sitl_mock.MockVehicle`) and the pilot's pymavlink transport
(``offboard.PymavlinkTransport``) open their links here, from one URL grammar (:mod:`mavwire._urls`,
MAVSDK's forms ``udpin``, ``udpout``, ``tcpin``, ``tcpout``, ``serial``, ``serial_flowcontrol``).

A link delivers *packets*: one datagram each for UDP; for byte streams (TCP, serial) whole MAVLink frames,
re-framed by pymavlink's own parser (:class:`StreamFramer`), since a read may end in the middle of a frame
or hold several. Junk in a stream comes out as its own packet, for the receiver to count as malformed.

Every packet arrives with the :class:`Channel` it came on: a UDP peer, a TCP connection, the serial port,
one end of an in-process pair. A reply goes back on that channel. :attr:`Link.channels` are the channels
that take unsolicited traffic (telemetry): for ``udpout`` the destination; for ``udpin`` the peer that
spoke first (it keeps the link while it speaks; another peer is answered but gets no telemetry, and takes
the link over only after the first was silent for ``takeover_after_s``, logged); every TCP connection;
the serial port; the other end of an in-process pair.

:func:`link_pair` makes two connected in-process endpoints carrying real MAVLink bytes without a socket,
so that a flight runs the pilot's transport against the mock vehicle on one event loop (or across the
loops of two threads)::

    vehicle_end, pilot_end = link_pair()
    async with MockVehicle(MockConfig(links=(vehicle_end,), speed="fast")) as vehicle:
        await Flight(PymavlinkTransport(pilot_end), controller, FlightConfig()).run()

Writes never block: a datagram socket whose buffer backs up, a stream whose peer stops reading, or a
serial port slower than the traffic drops whole messages, counted in :attr:`Link.counters`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
from collections import deque
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ._urls import Endpoint, parse_url

__all__ = ["Channel", "InProcessLink", "Link", "StreamFramer", "create_link", "link_pair", "parse_packet",
           "reset_parser"]

logger = logging.getLogger(__name__)

Address = tuple[str, int]
PacketHandler = Callable[[bytes, "Channel"], None]

#: Largest backlog of one channel's outgoing bytes before whole messages are dropped.
MAX_BACKLOG_BYTES = 256 * 1024
_RECONNECT_S = 0.5


# --- framing --------------------------------------------------------------------------------------------
def reset_parser(mav: mavlink.MAVLink) -> None:
    """Empty a pymavlink codec's receive buffer and parser state, as if it had never been fed.

    After a corrupt or truncated packet the codec may wait for bytes that never come; a receiver that
    decodes every packet on its own resets it after each, so that one bad packet cannot poison the next.
    """
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


def parse_packet(mav: mavlink.MAVLink, data: bytes) -> list[Any]:
    """The messages that ``data`` (a datagram, or bytes of a stream) completes, in order, on a codec with
    ``robust_parsing`` (its ``BAD_DATA`` chunks included).

    The same as pymavlink's ``parse_buffer`` (``[]`` for its ``None``), without the last call on an empty
    buffer that it makes to learn that nothing is left: a datagram of one message is parsed once.
    """
    m = mav.parse_char(data)
    if m is None:
        return []
    msgs = [m]
    while mav.buf_len() > 0 and (m := mav.parse_char(b"")) is not None:
        msgs.append(m)
    return msgs


class StreamFramer:
    """Cut a byte stream into whole MAVLink frames.

    pymavlink's parser keeps a partial frame between calls, so a frame split across reads comes out whole
    once its last byte arrived; bytes that are no frame (bad prefix, bad CRC) come out as their own chunk.

    Examples
    --------
    >>> mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    >>> frame = mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav)
    >>> f = StreamFramer()
    >>> f.feed(frame[:5]), f.feed(frame[5:] + frame) == [frame, frame]
    ([], True)
    """

    def __init__(self) -> None:
        self._mav = mavlink.MAVLink(None)
        self._mav.robust_parsing = True

    def feed(self, data: bytes) -> list[bytes]:
        """Take the bytes of one read; return the frames (and junk chunks) completed by them, in order."""
        try:
            msgs = parse_packet(self._mav, data)
        except Exception:  # the parser raises on some corrupt input: hand the lot on as junk
            pending = bytes(self._mav.buf[self._mav.buf_index:])
            reset_parser(self._mav)
            return [pending or bytes(data)]
        return [bytes(m.get_msgbuf()) for m in msgs]


# --- channels and links ---------------------------------------------------------------------------------
class Channel:
    """One conversation on a link: a UDP peer, a TCP connection, the serial port, an in-process end.

    Attributes
    ----------
    link : Link
        The link it belongs to.
    label : str
        For messages: ``"udp 127.0.0.1:14540"``, ``"tcp 127.0.0.1:40212"``, ``"serial /dev/ttyUSB0"``.
    peer : (str, int)
        The remote address (UDP, TCP), ``(device, baud)`` for serial, ``("inproc", 0)`` in process.
    last_heard_s : float
        Event-loop time of the last packet received on it, s (``-inf`` before the first).
    """

    def __init__(self, link: Link, label: str, peer: Address,
                 writer: Callable[[bytes], bool]) -> None:
        self.link = link
        self.label = label
        self.peer = peer
        self.last_heard_s = float("-inf")
        self.closed = False
        self._writer = writer

    def send(self, data: bytes) -> bool:
        """Send bytes; False when they did not go out (closed, nobody to send to, backlog full)."""
        if self.closed:
            return False
        ok = self._writer(data)
        if ok:
            self.link.counters["tx_bytes"] += len(data)
        else:
            self.link.counters["tx_dropped"] += 1
        return ok

    def __repr__(self) -> str:
        return f"Channel({self.label}{', closed' if self.closed else ''})"


class Link:
    """Base of every link: opened once with a packet handler, closed once.

    Parameters
    ----------
    endpoint : Endpoint
        Where it talks.

    Attributes
    ----------
    counters : dict[str, int]
        ``rx_bytes``, ``rx_packets``, ``tx_bytes``, ``tx_dropped``, ``channels_opened``, ``reconnects``.
    """

    def __init__(self, endpoint: Endpoint) -> None:
        self.endpoint = endpoint
        self.counters = dict.fromkeys(("rx_bytes", "rx_packets", "tx_bytes", "tx_dropped", "channels_opened",
                                       "reconnects"), 0)
        self._on_packet: PacketHandler | None = None
        self._on_channel: Callable[[Channel, bool], None] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._opened = False
        self._closed = False

    @property
    def url(self) -> str:
        """The URL of :attr:`endpoint`."""
        return self.endpoint.url

    async def open(self, on_packet: PacketHandler, *,
                   on_channel: Callable[[Channel, bool], None] | None = None) -> None:
        """Bind, listen, connect or open the device, and start delivering packets.

        Parameters
        ----------
        on_packet : callable(bytes, Channel)
            Called for every packet (datagram or re-framed frame) on the event loop; must not raise.
        on_channel : callable(Channel, bool) or None
            Told when a telemetry channel appears (True) or goes (False).

        Raises
        ------
        OSError
            The socket or device cannot be opened (a ``tcpout`` link keeps trying instead).
        RuntimeError
            Opened twice.
        """
        if self._opened:
            raise RuntimeError(f"the link {self.url} can be opened once")
        self._opened = True
        self._on_packet, self._on_channel = on_packet, on_channel
        self._loop = asyncio.get_running_loop()
        await self._open()

    async def _open(self) -> None:
        raise NotImplementedError

    @property
    def channels(self) -> list[Channel]:
        """The open channels that take unsolicited traffic (telemetry, heartbeats)."""
        raise NotImplementedError

    @property
    def local_address(self) -> Address:
        """``(host, port)`` bound (the real port when 0 was asked for); ``(device, baud)`` for serial."""
        raise NotImplementedError

    def send(self, data: bytes, to: Address | None = None) -> bool:
        """Send to ``to`` (datagram links only) or else on every telemetry channel; True if any took it."""
        sent = False
        for ch in self.channels:
            sent = ch.send(data) or sent
        return sent

    async def close(self) -> None:
        """Close sockets, connections and the device (idempotent)."""
        if self._closed:
            return
        self._closed = True
        await self._close()

    async def _close(self) -> None:
        raise NotImplementedError

    # helpers for the subclasses
    def _deliver(self, data: bytes, channel: Channel) -> None:
        assert self._loop is not None and self._on_packet is not None
        channel.last_heard_s = self._loop.time()
        self.counters["rx_packets"] += 1
        self._on_packet(data, channel)

    def _channel_event(self, channel: Channel, opened: bool) -> None:
        if opened:
            self.counters["channels_opened"] += 1
        logger.info("%s: %s %s", self.url, channel.label, "open" if opened else "closed")
        if self._on_channel is not None:
            self._on_channel(channel, opened)


# --- UDP --------------------------------------------------------------------------------------------------
class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, link: UdpLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.link._datagram(data, addr if len(addr) == 2 else (addr[0], addr[1]))

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable while nobody listens yet
        logger.debug("%s: socket error (ignored): %s", self.link.url, exc)


class UdpLink(Link):
    """``udpin`` / ``udpout``: one datagram socket.

    Parameters
    ----------
    endpoint : Endpoint
    takeover_after_s : float
        ``udpin``: silence of the peer that holds the link after which another peer may take it, s.
    max_peers : int
        Reply channels kept for other peers (least recently heard dropped first).
    """

    def __init__(self, endpoint: Endpoint, *, takeover_after_s: float = 3.0, max_peers: int = 16) -> None:
        super().__init__(endpoint)
        self.takeover_after_s = float(takeover_after_s)
        self._max_peers = int(max_peers)
        self._transport: asyncio.DatagramTransport | None = None
        self._owner: Channel | None = None
        self._others: dict[Address, Channel] = {}

    async def _open(self) -> None:
        ep, loop = self.endpoint, self._loop
        assert loop is not None
        if ep.mode == "udpin":
            local = (ep.host, ep.port)
        else:
            local = ("127.0.0.1" if ep.host.startswith("127.") else "0.0.0.0", 0)
        try:
            self._transport, _ = await loop.create_datagram_endpoint(lambda: _Datagrams(self),
                                                                     local_addr=local)
        except OSError as exc:
            raise OSError(exc.errno, f"cannot bind UDP {local[0]}:{local[1]}: {exc.strerror}") from None
        if ep.mode == "udpout":
            self._owner = self._channel((ep.host, ep.port))
            self._channel_event(self._owner, True)

    def _channel(self, addr: Address) -> Channel:
        return Channel(self, f"udp {addr[0]}:{addr[1]}", addr, lambda data: self._sendto(data, addr))

    def _sendto(self, data: bytes, addr: Address) -> bool:
        tr = self._transport
        if tr is None or tr.is_closing() or tr.get_write_buffer_size() > MAX_BACKLOG_BYTES:
            return False
        tr.sendto(data, addr)
        return True

    def _datagram(self, data: bytes, addr: Address) -> None:
        self.counters["rx_bytes"] += len(data)
        assert self._loop is not None and self._on_packet is not None
        owner = self._owner
        if owner is not None and owner.peer == addr:  # the hot path: the peer that holds the link
            owner.last_heard_s = self._loop.time()
            self.counters["rx_packets"] += 1
            self._on_packet(data, owner)
            return
        if self.endpoint.mode == "udpin" and (
                owner is None or self._loop.time() - owner.last_heard_s > self.takeover_after_s):
            ch = self._others.pop(addr, None) or self._channel(addr)
            if owner is not None:
                logger.warning("%s: %s was silent for more than %g s; %s takes the link over", self.url,
                               owner.label, self.takeover_after_s, ch.label)
                owner.closed = True
                self._channel_event(owner, False)
            self._owner = ch
            self._channel_event(ch, True)
        else:
            ch = self._others.get(addr)
            if ch is None:
                if len(self._others) >= self._max_peers:
                    oldest = min(self._others.values(), key=lambda c: c.last_heard_s)
                    del self._others[oldest.peer]
                ch = self._others[addr] = self._channel(addr)
                if owner is not None:
                    logger.info("%s: %s is answered; telemetry stays with %s", self.url, ch.label,
                                owner.label)
        self._deliver(data, ch)

    @property
    def channels(self) -> list[Channel]:
        return [] if self._owner is None else [self._owner]

    @property
    def local_address(self) -> Address:
        if self._transport is None:
            raise RuntimeError(f"the link {self.url} is not open")
        host, port = self._transport.get_extra_info("sockname")[:2]
        return host, port

    def send(self, data: bytes, to: Address | None = None) -> bool:
        if to is None:
            return super().send(data)
        ok = self._sendto(data, to)
        self.counters["tx_bytes" if ok else "tx_dropped"] += len(data) if ok else 1
        return ok

    async def _close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        if self._owner is not None:
            self._owner.closed = True


# --- byte streams: TCP ------------------------------------------------------------------------------------
class _Stream(asyncio.Protocol):
    """One TCP connection: re-frames what arrives, writes with a bounded backlog."""

    def __init__(self, link: Link, on_lost: Callable[[_Stream], None]) -> None:
        self.link = link
        self.framer = StreamFramer()
        self.transport: asyncio.Transport | None = None
        self.channel: Channel | None = None
        self._on_lost = on_lost

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        peer = transport.get_extra_info("peername") or ("?", 0)
        self.channel = Channel(self.link, f"tcp {peer[0]}:{peer[1]}", (peer[0], peer[1]), self._write)
        self.link._channel_event(self.channel, True)

    def data_received(self, data: bytes) -> None:
        self.link.counters["rx_bytes"] += len(data)
        assert self.channel is not None
        for frame in self.framer.feed(data):
            self.link._deliver(frame, self.channel)

    def connection_lost(self, exc: Exception | None) -> None:
        if self.channel is not None:
            self.channel.closed = True
            self.link._channel_event(self.channel, False)
        self.transport = None
        self._on_lost(self)

    def _write(self, data: bytes) -> bool:
        tr = self.transport
        if tr is None or tr.is_closing() or tr.get_write_buffer_size() > MAX_BACKLOG_BYTES:
            return False
        tr.write(data)
        return True


class TcpServerLink(Link):
    """``tcpin``: listen; every accepted connection is a telemetry channel of its own."""

    def __init__(self, endpoint: Endpoint) -> None:
        super().__init__(endpoint)
        self._server: asyncio.Server | None = None
        self._streams: list[_Stream] = []

    async def _open(self) -> None:
        ep, loop = self.endpoint, self._loop
        assert loop is not None

        def factory() -> _Stream:
            s = _Stream(self, self._streams.remove)
            self._streams.append(s)
            return s

        try:
            self._server = await loop.create_server(factory, ep.host, ep.port, reuse_address=True)
        except OSError as exc:
            raise OSError(exc.errno, f"cannot listen on TCP {ep.host}:{ep.port}: {exc.strerror}") from None

    @property
    def channels(self) -> list[Channel]:
        return [s.channel for s in self._streams if s.channel is not None and not s.channel.closed]

    @property
    def local_address(self) -> Address:
        if self._server is None or not self._server.sockets:
            raise RuntimeError(f"the link {self.url} is not open")
        host, port = self._server.sockets[0].getsockname()[:2]
        return host, port

    async def _close(self) -> None:
        if self._server is not None:
            self._server.close()
        for s in list(self._streams):
            if s.transport is not None:
                s.transport.abort()
        if self._server is not None:
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(1.0):
                    await self._server.wait_closed()
            self._server = None


class TcpClientLink(Link):
    """``tcpout``: connect, and connect again every 0.5 s while the link is down (until closed)."""

    def __init__(self, endpoint: Endpoint, *, reconnect_s: float = _RECONNECT_S) -> None:
        super().__init__(endpoint)
        self.reconnect_s = float(reconnect_s)
        self._stream: _Stream | None = None
        self._task: asyncio.Task[None] | None = None
        self._lost: asyncio.Event | None = None
        self.last_error: str | None = None

    async def _open(self) -> None:
        self._lost = asyncio.Event()
        self._task = asyncio.create_task(self._keep_connected(), name=f"link {self.url}")

    async def _keep_connected(self) -> None:
        loop, ep = self._loop, self.endpoint
        assert loop is not None and self._lost is not None
        first = True
        while True:
            self._lost.clear()
            try:
                _, stream = await loop.create_connection(lambda: _Stream(self, self._stream_lost),
                                                         ep.host, ep.port)
            except OSError as exc:
                if self.last_error != str(exc):
                    logger.info("%s: cannot connect: %s (retrying every %g s)", self.url, exc.strerror or exc,
                                self.reconnect_s)
                self.last_error = str(exc.strerror or exc)
                await asyncio.sleep(self.reconnect_s)
                continue
            self.last_error = None
            if not first:
                self.counters["reconnects"] += 1
            first = False
            self._stream = stream
            await self._lost.wait()
            self._stream = None
            await asyncio.sleep(self.reconnect_s)

    def _stream_lost(self, stream: _Stream) -> None:
        if self._lost is not None:
            self._lost.set()

    @property
    def channels(self) -> list[Channel]:
        s = self._stream
        return [s.channel] if s is not None and s.channel is not None and not s.channel.closed else []

    @property
    def local_address(self) -> Address:
        s = self._stream
        if s is None or s.transport is None:
            return ("0.0.0.0", 0)
        host, port = s.transport.get_extra_info("sockname")[:2]
        return host, port

    async def _close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
        s = self._stream
        if s is not None and s.transport is not None:
            s.transport.abort()
        self._stream = None


# --- byte streams: serial ---------------------------------------------------------------------------------
class SerialLink(Link):
    """``serial``: a serial device through pyserial, its file descriptor watched by the event loop.

    pyserial opens the device, puts it in raw mode and sets the baud rate and flow control; reads and writes
    are non-blocking on the descriptor (the event loop's reader and writer callbacks), with a bounded
    backlog of whole messages. An I/O error (a USB radio unplugged, the other end of a pseudo-terminal
    gone) closes the port; it is opened again every 0.5 s until the link is closed.
    """

    def __init__(self, endpoint: Endpoint, *, reopen_s: float = _RECONNECT_S) -> None:
        super().__init__(endpoint)
        self.reopen_s = float(reopen_s)
        self._serial: Any = None
        self._fd: int | None = None
        self._out: deque[memoryview] = deque()
        self._backlog = 0
        self._framer = StreamFramer()
        self._channel: Channel | None = None
        self._reopen: asyncio.Task[None] | None = None

    def _open_device(self) -> None:
        import serial  # pyserial

        ep = self.endpoint
        try:
            ser = serial.Serial(ep.device, ep.baud, rtscts=ep.flow_control, timeout=0, exclusive=True)
        except (serial.SerialException, ValueError) as exc:
            errno = getattr(exc, "errno", None)
            why = os.strerror(errno) if errno else str(exc)
            raise OSError(errno or 0, f"cannot open serial port {ep.device}: {why}") from None
        self._serial, self._fd = ser, ser.fileno()
        os.set_blocking(self._fd, False)
        self._framer = StreamFramer()
        assert self._loop is not None
        self._loop.add_reader(self._fd, self._readable)
        self._channel = Channel(self, f"serial {ep.device}", (ep.device, ep.baud), self._write)
        self._channel_event(self._channel, True)

    async def _open(self) -> None:
        self._open_device()

    def _readable(self) -> None:
        assert self._fd is not None
        try:
            data = os.read(self._fd, 4096)
        except BlockingIOError:
            return
        except OSError as exc:
            self._drop_device(exc)
            return
        if not data:  # readable but empty: the line hung up (as pyserial reads it too)
            self._drop_device(OSError(0, "device reports readiness to read but returned no data"))
            return
        self.counters["rx_bytes"] += len(data)
        assert self._channel is not None
        for frame in self._framer.feed(data):
            self._deliver(frame, self._channel)

    def _write(self, data: bytes) -> bool:
        if self._fd is None:
            return False
        if self._backlog + len(data) > MAX_BACKLOG_BYTES:
            return False
        if not self._out:
            try:
                n = os.write(self._fd, data)
            except BlockingIOError:
                n = 0
            except OSError as exc:
                self._drop_device(exc)
                return False
            if n == len(data):
                return True
            data = data[n:]
            assert self._loop is not None
            self._loop.add_writer(self._fd, self._writable)
        self._out.append(memoryview(bytes(data)))
        self._backlog += len(data)
        return True

    def _writable(self) -> None:
        assert self._fd is not None and self._loop is not None
        while self._out:
            head = self._out[0]
            try:
                n = os.write(self._fd, head)
            except BlockingIOError:
                return
            except OSError as exc:
                self._drop_device(exc)
                return
            self._backlog -= n
            if n < len(head):
                self._out[0] = head[n:]
                return
            self._out.popleft()
        self._loop.remove_writer(self._fd)

    def _release(self) -> None:
        if self._fd is not None and self._loop is not None:
            self._loop.remove_reader(self._fd)
            self._loop.remove_writer(self._fd)
        if self._serial is not None:
            with contextlib.suppress(Exception):
                self._serial.close()
        self._serial = self._fd = None
        self._out.clear()
        self._backlog = 0
        if self._channel is not None:
            self._channel.closed = True
            self._channel_event(self._channel, False)
            self._channel = None

    def _drop_device(self, exc: OSError) -> None:
        logger.warning("%s: %s; reopening every %g s", self.url, exc.strerror or exc, self.reopen_s)
        self._release()
        if not self._closed and self._reopen is None:
            self._reopen = asyncio.get_running_loop().create_task(self._reopen_loop())

    async def _reopen_loop(self) -> None:
        try:
            while not self._closed:
                await asyncio.sleep(self.reopen_s)
                try:
                    self._open_device()
                except OSError:
                    continue
                self.counters["reconnects"] += 1
                return
        finally:
            self._reopen = None

    @property
    def channels(self) -> list[Channel]:
        return [self._channel] if self._channel is not None else []

    @property
    def local_address(self) -> Address:
        return (self.endpoint.device, self.endpoint.baud)

    async def _close(self) -> None:
        task = self._reopen
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._release()


# --- in process -------------------------------------------------------------------------------------------
class InProcessLink(Link):
    """One end of an in-process pair (see :func:`link_pair`): packets are real MAVLink bytes, no socket.

    A packet is delivered on the receiving end's event loop, in order, after the sender's call returns
    (``call_soon``; ``call_soon_threadsafe`` when the two ends run on different loops). Before the other end
    is open, or after it closed, packets are dropped and counted, as UDP would.
    """

    def __init__(self, name: str) -> None:
        super().__init__(Endpoint("inproc"))
        self.name = name
        self._peer: InProcessLink | None = None
        self._channel: Channel | None = None

    async def _open(self) -> None:
        self._channel = Channel(self, f"inproc {self.name}", ("inproc", 0), self._write)
        self._channel_event(self._channel, True)

    def _write(self, data: bytes) -> bool:
        peer = self._peer
        if peer is None or peer._loop is None or peer._closed or peer._loop.is_closed():
            return False
        data = bytes(data)
        try:
            if peer._loop is self._loop:
                peer._loop.call_soon(peer._receive, data)
            else:
                peer._loop.call_soon_threadsafe(peer._receive, data)
        except RuntimeError:  # the other end's loop closed meanwhile
            return False
        return True

    def _receive(self, data: bytes) -> None:
        if self._closed or self._channel is None:
            return
        self.counters["rx_bytes"] += len(data)
        self._deliver(data, self._channel)

    @property
    def channels(self) -> list[Channel]:
        return [self._channel] if self._channel is not None and not self._closed else []

    @property
    def local_address(self) -> Address:
        return ("inproc", 0)

    async def _close(self) -> None:
        if self._channel is not None:
            self._channel.closed = True


def link_pair(name: str = "pair") -> tuple[InProcessLink, InProcessLink]:
    """Two connected in-process link ends: what one sends, the other receives.

    Parameters
    ----------
    name : str
        Label of the pair in messages.

    Returns
    -------
    (InProcessLink, InProcessLink)
        Give one to the vehicle (``MockConfig(links=(a,))``) and the other to the pilot
        (``PymavlinkTransport(b)``). Each end can be opened once.
    """
    a, b = InProcessLink(f"{name}/0"), InProcessLink(f"{name}/1")
    a._peer, b._peer = b, a
    return a, b


def create_link(spec: str | Endpoint | Link, *, allow_remote: bool = False,
                takeover_after_s: float = 3.0) -> Link:
    """A link, not yet open, from a URL, a parsed :class:`Endpoint` or an existing :class:`Link`.

    Parameters
    ----------
    spec : str or Endpoint or Link
        A URL in the grammar of :func:`parse_url`; a link is returned as it is.
    allow_remote : bool
        Passed to :func:`parse_url`.
    takeover_after_s : float
        ``udpin``: see :class:`UdpLink`.

    Raises
    ------
    ValueError
        A bad URL (see :func:`parse_url`).
    """
    if isinstance(spec, Link):
        return spec
    ep = spec if isinstance(spec, Endpoint) else parse_url(spec, allow_remote=allow_remote)
    if ep.mode in ("udpin", "udpout"):
        return UdpLink(ep, takeover_after_s=takeover_after_s)
    if ep.mode == "tcpin":
        return TcpServerLink(ep)
    if ep.mode == "tcpout":
        return TcpClientLink(ep)
    if ep.mode == "serial":
        return SerialLink(ep)
    raise ValueError(f"an in-process link is made with link_pair(), not from {ep.url!r}")
