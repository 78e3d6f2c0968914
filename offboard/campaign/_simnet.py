"""A simulated clock and a simulated loopback network for one event loop: flights as pure functions.

:class:`SimulatedLoop` is an ordinary asyncio selector event loop with two changes:

* **Time is simulated.** ``loop.time()`` starts at 0 and only moves when the loop has nothing ready to run:
  then it jumps to the next scheduled timer instead of sleeping. Every ``asyncio.sleep``, ``asyncio.timeout``
  and ``loop.time()`` of the code that runs on it (the flight, the transports, the mock vehicle) sees that
  clock, so a 30 s flight takes as long as its computation, and the order of events does not depend on how
  busy the machine is.
* **UDP on 127.0.0.1 is in memory.** ``create_datagram_endpoint`` with a loopback ``local_addr`` returns a
  :class:`MemoryDatagramTransport` bound to a port of the loop's own address table (port 0 picks the next
  free one); ``sendto`` delivers the bytes to the protocol bound at the destination after ``latency_s`` of
  simulated time, in send order. The bytes are the real MAVLink frames the codecs produce; a datagram to an
  address nobody holds is dropped, as UDP would.

Together: the same :class:`~offboard.Flight`, :class:`~offboard.PymavlinkTransport` and
:class:`sitl_mock.MockVehicle` code as over real sockets, but a flight is a deterministic function of its
inputs (same inputs, bit-identical telemetry, setpoints and results, in any process, on any machine).

The latency matters with the lockstep vehicle (``speed="fast"``): one step per setpoint, so without it the
controller and the vehicle would ping-pong forever in zero simulated time and no timer would ever come due.
Loop time then runs at ``2 latency / dt`` of vehicle time (the default 50 microseconds: 1/100 at 100 Hz);
the campaign takes 0.4 of a control period, so that the round trip fits in one period and the flight's waits
and timeouts, which count loop time, keep about their real-time meaning.
Nothing may run in threads (``run_in_executor``, ``getaddrinfo`` of names): the loop refuses to wait on the
wall clock and raises :class:`SimulationDeadlock` if nothing is scheduled.
"""

from __future__ import annotations

import asyncio
import collections
import ipaddress
import selectors
from collections.abc import Callable
from typing import Any

__all__ = ["MemoryDatagramTransport", "SimulatedLoop", "SimulationDeadlock", "run_simulated"]

Address = tuple[str, int]
_FIRST_PORT = 20000


class SimulationDeadlock(RuntimeError):
    """The simulated loop has nothing ready and nothing scheduled: it would wait forever."""


class _SimulatedSelector(selectors.BaseSelector):
    """A selector that polls its file descriptors without waiting and advances the simulated clock."""

    def __init__(self, clock: list[float]) -> None:
        self._real = selectors.DefaultSelector()
        self._clock = clock

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        return self._real.unregister(fileobj)

    def modify(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.modify(fileobj, events, data)

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        if timeout == 0:  # callbacks are ready: the descriptors (only the loop's own wake-up pipe, with no
            return []     # threads) are polled when they are done, before the clock moves
        ready = self._real.select(0)
        if ready:
            return ready
        if timeout is None:
            raise SimulationDeadlock("the simulated loop has nothing to run and nothing scheduled")
        self._clock[0] += max(0.0, float(timeout))
        return []

    def close(self) -> None:
        self._real.close()

    def get_map(self) -> Any:
        return self._real.get_map()


class MemoryDatagramTransport(asyncio.DatagramTransport):
    """One in-memory UDP endpoint of a :class:`SimulatedLoop` (what ``create_datagram_endpoint`` returns)."""

    def __init__(self, loop: SimulatedLoop, protocol: asyncio.DatagramProtocol, address: Address,
                 remote: Address | None) -> None:
        super().__init__()
        self._loop = loop
        self._protocol = protocol
        self._address = address
        self._remote = remote
        self._closing = False

    def get_extra_info(self, name: str, default: Any = None) -> Any:
        if name == "sockname":
            return self._address
        if name == "peername":
            return self._remote
        return default

    def is_closing(self) -> bool:
        return self._closing

    def get_write_buffer_size(self) -> int:
        return 0

    def sendto(self, data: Any, addr: Address | None = None) -> None:
        if self._closing:
            return
        dest = addr if addr is not None else self._remote
        if dest is None:
            raise ValueError("no destination address")
        self._loop._deliver(bytes(data), self._address, (str(dest[0]), int(dest[1])))

    def close(self) -> None:
        if self._closing:
            return
        self._closing = True
        self._loop._unbind(self._address)
        self._loop.call_soon(self._protocol.connection_lost, None)

    def abort(self) -> None:
        self.close()


class SimulatedLoop(asyncio.SelectorEventLoop):
    """An event loop on simulated time with an in-memory loopback UDP network (module documentation).

    Parameters
    ----------
    latency_s : float
        Simulated one-way delay of a datagram, s (default 50 microseconds).
    """

    def __init__(self, *, latency_s: float = 50e-6) -> None:
        self._clock = [0.0]
        super().__init__(_SimulatedSelector(self._clock))
        self.latency_s = float(latency_s)
        self._bound: dict[Address, asyncio.DatagramProtocol] = {}
        self._next_port = _FIRST_PORT
        self._queues: dict[Address, collections.deque[tuple[bytes, Address]]] = {}
        self.datagrams = {"delivered": 0, "dropped": 0}

    def time(self) -> float:
        """Simulated seconds since the loop was made."""
        return self._clock[0]

    # --- the network -----------------------------------------------------------------------------------
    async def create_datagram_endpoint(self, protocol_factory: Callable[[], asyncio.BaseProtocol],  # type: ignore[override]
                                       local_addr: Address | None = None, remote_addr: Address | None = None,
                                       **kwargs: Any) -> tuple[MemoryDatagramTransport, Any]:
        """An in-memory endpoint bound to ``local_addr`` (a loopback address; port 0: a free port).

        Raises
        ------
        OSError
            A non-loopback address, or an address already bound.
        """
        host, port = local_addr if local_addr is not None else ("127.0.0.1", 0)
        host = "127.0.0.1" if host in ("localhost", "0.0.0.0") else str(host)
        try:
            loopback = ipaddress.IPv4Address(host).is_loopback
        except ValueError:
            loopback = False
        if not loopback:
            raise OSError(99, f"the simulated network has loopback addresses only, not {host}")
        if int(port) == 0:
            while (host, self._next_port) in self._bound:
                self._next_port += 1
            port = self._next_port
            self._next_port += 1
        address = (host, int(port))
        if address in self._bound:
            raise OSError(98, f"address {host}:{port} already in use")
        protocol = protocol_factory()
        transport = MemoryDatagramTransport(self, protocol, address, remote_addr)  # type: ignore[arg-type]
        self._bound[address] = protocol  # type: ignore[assignment]
        protocol.connection_made(transport)
        return transport, protocol

    def _unbind(self, address: Address) -> None:
        self._bound.pop(address, None)

    def _deliver(self, data: bytes, source: Address, dest: Address) -> None:
        queue = self._queues.setdefault(dest, collections.deque())
        queue.append((data, source))
        self.call_later(self.latency_s, self._receive, dest)

    def _receive(self, dest: Address) -> None:
        data, source = self._queues[dest].popleft()
        protocol = self._bound.get(dest)
        if protocol is None:
            self.datagrams["dropped"] += 1
            return
        self.datagrams["delivered"] += 1
        protocol.datagram_received(data, source)

    # --- no threads: nothing outside the simulation may advance it ---------------------------------------
    def run_in_executor(self, executor: Any, func: Callable[..., Any], *args: Any) -> asyncio.Future[Any]:
        raise RuntimeError("the simulated loop runs no threads (run_in_executor)")


def run_simulated(coro: Any, *, latency_s: float = 50e-6) -> Any:
    """Run ``coro`` to completion on a fresh :class:`SimulatedLoop` and close it; return its result."""
    with asyncio.Runner(loop_factory=lambda: SimulatedLoop(latency_s=latency_s)) as runner:
        return runner.run(coro)
