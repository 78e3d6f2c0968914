"""A lossy UDP proxy for tests: between a MAVLink client and a vehicle, on 127.0.0.1 only.

The client talks to :attr:`LossyProxy.port`; the proxy forwards to the vehicle's address from its own
socket and sends the vehicle's answers back to the client that spoke last. Each direction (``up``: client to
vehicle, ``down``: vehicle to client) has its own :class:`Impairment`: drop, delay with jitter (which reorders
datagrams when the jitter exceeds their spacing), duplicate, explicit reorder (hold one datagram back), and
black-out windows. One seeded :class:`random.Random` per direction makes a run repeatable for a given
arrival order. Everything is bounded: the proxy closes itself after ``lifetime_s``, and closing drops what is
still queued.

>>> async with LossyProxy(("127.0.0.1", vehicle_port), up=Impairment(drop=0.3)) as proxy:  # doctest: +SKIP
...     client_url = f"udpout://127.0.0.1:{proxy.port}"
"""

from __future__ import annotations

import asyncio
import contextlib
import random
from dataclasses import dataclass, field
from typing import Any

Address = tuple[str, int]


@dataclass(frozen=True)
class Impairment:
    """What happens to the datagrams of one direction.

    Attributes
    ----------
    drop : float
        Probability that a datagram is lost, in [0, 1].
    delay_s, jitter_s : float
        Every datagram is delivered after ``delay_s`` plus a uniform draw in ``[-jitter_s, jitter_s]``
        (never negative), s.
    duplicate : float
        Probability that a datagram is delivered twice (the copy gets its own delay).
    reorder : float
        Probability that a datagram is held back and delivered right after the next one.
    blackouts : tuple of (start_s, end_s)
        Windows, in seconds from the proxy's start, in which everything is lost.
    """

    drop: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    blackouts: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {v!r}")
        if self.delay_s < 0 or self.jitter_s < 0:
            raise ValueError("delay_s and jitter_s must be >= 0")
        for start, end in self.blackouts:
            if not 0 <= start < end:
                raise ValueError(f"black-out window must be 0 <= start < end, got {(start, end)!r}")


@dataclass
class _Direction:
    impairment: Impairment
    rng: random.Random
    held: bytes | None = None
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(
        ("in", "out", "dropped", "blacked_out", "duplicated", "reordered"), 0))


class _Side(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Any) -> None:
        self.on_datagram = on_datagram

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self.on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:  # nobody listening yet: not fatal
        pass


class LossyProxy:
    """A seeded, impairing UDP relay on 127.0.0.1 (async context manager).

    Parameters
    ----------
    vehicle : (host, port)
        Where the vehicle listens (a loopback address).
    up, down : Impairment
        Client-to-vehicle and vehicle-to-client impairments.
    seed : int
        Seeds both directions' generators.
    lifetime_s : float
        The proxy closes itself after this long, s.
    """

    def __init__(self, vehicle: Address, *, up: Impairment | None = None, down: Impairment | None = None,
                 seed: int = 0, lifetime_s: float = 300.0) -> None:
        if not vehicle[0].startswith("127."):
            raise ValueError("the lossy proxy relays on loopback only")
        self.vehicle = vehicle
        self.up = _Direction(up or Impairment(), random.Random(seed * 2 + 1))
        self.down = _Direction(down or Impairment(), random.Random(seed * 2 + 2))
        self.lifetime_s = lifetime_s
        self._front: asyncio.DatagramTransport | None = None
        self._back: asyncio.DatagramTransport | None = None
        self._client: Address | None = None
        self._timers: set[asyncio.TimerHandle] = set()
        self._t0 = 0.0
        self._closer: asyncio.TimerHandle | None = None
        self._manual_blackout_until = -1.0

    @property
    def port(self) -> int:
        """The port clients talk to."""
        assert self._front is not None
        return self._front.get_extra_info("sockname")[1]

    @property
    def counts(self) -> dict[str, dict[str, int]]:
        """Per direction: datagrams in, out, dropped, blacked out, duplicated, reordered."""
        return {"up": dict(self.up.counts), "down": dict(self.down.counts)}

    def now_s(self) -> float:
        """Seconds since the proxy started."""
        return asyncio.get_running_loop().time() - self._t0

    def blackout(self, duration_s: float) -> None:
        """Lose everything, both ways, from now for ``duration_s``."""
        self._manual_blackout_until = self.now_s() + duration_s

    async def __aenter__(self) -> LossyProxy:
        loop = asyncio.get_running_loop()
        self._t0 = loop.time()
        self._front, _ = await loop.create_datagram_endpoint(lambda: _Side(self._from_client),
                                                             local_addr=("127.0.0.1", 0))
        self._back, _ = await loop.create_datagram_endpoint(lambda: _Side(self._from_vehicle),
                                                            local_addr=("127.0.0.1", 0))
        self._closer = loop.call_later(self.lifetime_s, self.close)
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop relaying (idempotent); queued datagrams are dropped."""
        for t in self._timers:
            t.cancel()
        self._timers.clear()
        if self._closer is not None:
            self._closer.cancel()
        for tr in (self._front, self._back):
            if tr is not None:
                tr.close()
        self._front = self._back = None

    # ------------------------------------------------------------------------------------------------
    def _from_client(self, data: bytes, addr: Address) -> None:
        self._client = addr
        self._relay(self.up, data, lambda d: self._back is not None and self._back.sendto(d, self.vehicle))

    def _from_vehicle(self, data: bytes, addr: Address) -> None:
        if self._client is None:
            return
        client = self._client
        self._relay(self.down, data, lambda d: self._front is not None and self._front.sendto(d, client))

    def _blacked_out(self, d: _Direction) -> bool:
        t = self.now_s()
        return t < self._manual_blackout_until or any(a <= t < b for a, b in d.impairment.blackouts)

    def _relay(self, d: _Direction, data: bytes, send: Any) -> None:
        imp, rng = d.impairment, d.rng
        d.counts["in"] += 1
        if self._blacked_out(d):
            d.counts["blacked_out"] += 1
            return
        if rng.random() < imp.drop:
            d.counts["dropped"] += 1
            return
        copies = [data]
        if rng.random() < imp.duplicate:
            d.counts["duplicated"] += 1
            copies.append(data)
        if d.held is None and rng.random() < imp.reorder:
            d.held = data  # delivered right after the next datagram
            d.counts["reordered"] += 1
            return
        if d.held is not None:
            copies.append(d.held)
            d.held = None
        for c in copies:
            self._deliver(d, c, send)

    def _deliver(self, d: _Direction, data: bytes, send: Any) -> None:
        imp = d.impairment
        delay = max(0.0, imp.delay_s + (d.rng.uniform(-imp.jitter_s, imp.jitter_s) if imp.jitter_s else 0.0))

        def out() -> None:
            self._timers.discard(handle)
            d.counts["out"] += 1
            with contextlib.suppress(OSError):
                send(data)

        if delay == 0.0:
            d.counts["out"] += 1
            with contextlib.suppress(OSError):
                send(data)
            return
        handle = asyncio.get_running_loop().call_later(delay, out)
        self._timers.add(handle)
