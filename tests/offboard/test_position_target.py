"""Position + velocity + acceleration setpoints reach the mock as PX4 reads them, over both transports."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from offboard import PositionTargetNed, PymavlinkTransport
from sitl_mock import MockConfig, MockVehicle

TARGET = PositionTargetNed(1.5, -2.0, -3.0, 0.4, -0.2, 0.1, 0.05, 0.0, -0.02, 0.7, 0.3)


def _transport(kind: str, url: str):
    if kind == "mavsdk":
        from offboard.transports._mavsdk import MavsdkTransport

        return MavsdkTransport(url)
    return PymavlinkTransport(url)


@pytest.mark.parametrize("kind", ["pymavlink", "mavsdk"])
async def test_position_target_is_parsed_by_the_vehicle(kind: str) -> None:
    async with asyncio.timeout(20.0), MockVehicle(MockConfig(url="udpin://127.0.0.1:0")) as vehicle:
        link = _transport(kind, f"udpout://127.0.0.1:{vehicle.address[1]}")
        await link.open(timeout_s=5.0)
        try:
            while vehicle.counters["setpoints"] == 0:
                await link.send_position_target(TARGET)
                await asyncio.sleep(0.05)
            with pytest.raises(ValueError):
                await link.send_position_target(PositionTargetNed(*[float("nan")] * 11))
        finally:
            await link.close()
        assert vehicle.counters["rejected_setpoints"] == 0
        sp = vehicle._sim._offboard
        assert sp is not None and sp.use_position.all() and sp.use_velocity.all()
        np.testing.assert_allclose(sp.position_ned_m, [1.5, -2.0, -3.0], rtol=1e-6)
        np.testing.assert_allclose(sp.velocity_ned_m_s, [0.4, -0.2, 0.1], rtol=1e-6)
        assert sp.yaw_rad == pytest.approx(0.7, rel=1e-5) and sp.yaw_rate_rad_s is None
