"""A plain pymavlink ground station for the mock's tests (the dialect codec over an asyncio socket)."""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

# PX4 custom modes (main, sub) as DO_SET_MODE takes them.
PX4_OFFBOARD = (6, 0)
PX4_HOLD = (4, 3)
PX4_LAND = (4, 6)

VEL_YAWRATE_MASK = 0x05C7  # velocity + yaw rate (MAVSDK's value)
VEL_ONLY_MASK = 0x0DC7


class Gcs(asyncio.DatagramProtocol):
    """A minimal ground station: decodes every datagram, keeps the latest of each type, waits for messages."""

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.transport: asyncio.DatagramTransport | None = None
        self.peer: tuple[str, int] | None = None
        self.latest: dict[str, Any] = {}
        self.received: dict[str, int] = {}
        self.statustexts: list[str] = []
        self.on_message: Callable[[Any], None] | None = None
        self._waiters: list[tuple[Callable[[Any], bool], asyncio.Future[Any]]] = []

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.peer = addr
        for msg in self.mav.parse_buffer(data) or []:
            kind = msg.get_type()
            self.latest[kind] = msg
            self.received[kind] = self.received.get(kind, 0) + 1
            if kind == "STATUSTEXT":
                self.statustexts.append(msg.text)
            if self.on_message is not None:
                self.on_message(msg)
            for pred, fut in list(self._waiters):
                if not fut.done() and pred(msg):
                    fut.set_result(msg)

    @property
    def address(self) -> tuple[str, int]:
        assert self.transport is not None
        return self.transport.get_extra_info("sockname")[:2]

    def send(self, msg: Any) -> None:
        assert self.transport is not None and self.peer is not None
        self.transport.sendto(msg.pack(self.mav), self.peer)
        self.mav.seq = (self.mav.seq + 1) % 256

    def send_raw(self, data: bytes) -> None:
        assert self.transport is not None and self.peer is not None
        self.transport.sendto(data, self.peer)

    async def wait_for(self, kind: str, pred: Callable[[Any], bool] | None = None, *,
                       timeout: float = 5.0) -> Any:
        """The next message of type ``kind`` (satisfying ``pred``) received from now on."""
        fut: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        entry = (lambda m: m.get_type() == kind and (pred is None or pred(m)), fut)
        self._waiters.append(entry)
        try:
            async with asyncio.timeout(timeout):
                return await fut
        finally:
            self._waiters.remove(entry)

    async def command(self, command: int, *params: float, timeout: float = 3.0) -> int:
        """Send COMMAND_LONG to system 1 / component 1 and return the ACK's result."""
        p = [*params, *([0.0] * (7 - len(params)))]
        waiting = asyncio.create_task(self.wait_for("COMMAND_ACK", lambda m: m.command == command,
                                                      timeout=timeout))
        await asyncio.sleep(0)
        self.send(self.mav.command_long_encode(1, 1, command, 0, *p))
        return (await waiting).result

    async def set_mode(self, main_sub: tuple[int, int]) -> int:
        return await self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                  *main_sub)

    def velocity(self, vn: float, ve: float, vd: float, yaw_rate: float = 0.0, *,
                 mask: int = VEL_YAWRATE_MASK, frame: int = mavlink.MAV_FRAME_LOCAL_NED,
                 target_system: int = 1) -> None:
        nan = math.nan
        self.send(self.mav.set_position_target_local_ned_encode(
            0, target_system, 1, frame, mask, nan, nan, nan, vn, ve, vd, nan, nan, nan, nan, yaw_rate))


@pytest.fixture
async def gcs() -> AsyncIterator[Gcs]:
    """A ground station bound to a free port on 127.0.0.1 (PX4 SITL layout: the vehicle sends to it)."""
    loop = asyncio.get_running_loop()
    transport, proto = await loop.create_datagram_endpoint(Gcs, local_addr=("127.0.0.1", 0))
    try:
        yield proto
    finally:
        transport.close()


@pytest.fixture(params=["linear", "multirotor"])
def plant(request: pytest.FixtureRequest) -> str:
    """The mock's plant: the uncertain model itself, or rotorpy's rigid body behind a PX4-style controller."""
    if request.param == "multirotor":
        pytest.importorskip("rotorpy", reason="the multirotor plant needs the 'sim' extra")
    return request.param
