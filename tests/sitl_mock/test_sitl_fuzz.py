"""Hostile input for a bounded time: random bytes, corrupt frames, valid-but-hostile messages, floods."""

from __future__ import annotations

import asyncio
import math
import random
import time

import numpy as np
from conftest import Gcs
from pymavlink.dialects.v20 import common as mavlink

from sitl_mock import MockConfig, MockVehicle

FUZZ_SECONDS = 3.0
WINDOW_S = 0.25
BURST = 40  # datagrams sent back to back before waiting for the vehicle to take them
NASTY = [math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e9, -1e9, 0.0, -0.0, 1.0, -7.5, 250.0, 1e-40]
# SET_MESSAGE_INTERVAL is left out: switching streams off is a legitimate request (tested elsewhere), and
# this test checks that the telemetry keeps coming.
COMMANDS = [mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_NAV_TAKEOFF,
            mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
            0, 1, 65535, 31000, 42424]


def _value(rng: random.Random) -> float:
    return rng.choice(NASTY) if rng.random() < 0.6 else rng.uniform(-100.0, 100.0)


def _hostile_message(gcs: Gcs, rng: random.Random):
    mav = gcs.mav
    kind = rng.randrange(6)
    target = 1 if rng.random() < 0.8 else rng.choice([0, 2, 7, 255])
    if kind == 0:
        return mav.set_position_target_local_ned_encode(
            rng.randrange(2**32), target, rng.choice([0, 1, 1, 5]), rng.choice([1, 1, 1, 8, 8, 0, 7, 9, 21]),
            rng.choice([0x05C7, 0x09C7, 0x0DC7, 0x0DF8, rng.randrange(65536)]),
            *(_value(rng) for _ in range(11)))
    if kind == 1:
        return mav.command_long_encode(target, rng.choice([0, 1, 1, 1, 100]), rng.choice(COMMANDS),
                                       rng.randrange(256), *(_value(rng) for _ in range(7)))
    if kind == 2:
        return mav.command_int_encode(target, 1, rng.randrange(20), rng.choice(COMMANDS), 0, 0,
                                      *(_value(rng) for _ in range(4)), rng.randrange(-2**31, 2**31),
                                      rng.randrange(-2**31, 2**31), _value(rng))
    if kind == 3:
        name = rng.choice([b"MIS_TAKEOFF_ALT", b"COM_OF_LOSS_T", b"COM_OBL_RC_ACT", b"\xff\xfe garbage", b""])
        return mav.param_set_encode(target, 1, name, _value(rng), rng.randrange(256))
    if kind == 4:
        return mav.param_request_read_encode(target, 1, bytes(rng.randrange(256) for _ in range(16)),
                                             rng.randrange(-32768, 32768))
    return mav.heartbeat_encode(rng.randrange(256), rng.randrange(256), rng.randrange(256),
                                rng.randrange(2**32), rng.randrange(256))


def _datagram(gcs: Gcs, rng: random.Random) -> bytes:
    choice = rng.random()
    if choice < 0.25:  # random bytes, sometimes starting like a MAVLink frame
        junk = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300)))
        return (bytes([rng.choice([0xFD, 0xFE])]) + junk) if rng.random() < 0.5 else junk
    packet = _hostile_message(gcs, rng).pack(gcs.mav)
    gcs.mav.seq = (gcs.mav.seq + 1) % 256
    if choice < 0.45:  # corrupt one byte (CRC error) or truncate
        buf = bytearray(packet)
        if rng.random() < 0.5:
            buf[rng.randrange(len(buf))] ^= 1 << rng.randrange(8)
            return bytes(buf)
        return bytes(buf[: rng.randrange(len(buf))])
    if choice < 0.55:  # several frames, or a frame and trailing junk, in one datagram
        return packet * rng.randrange(2, 5) + bytes(rng.randrange(256) for _ in range(rng.randrange(5)))
    return packet


async def test_fuzz_keeps_the_vehicle_flying(gcs: Gcs) -> None:
    rng = random.Random(1234)
    cfg = MockConfig(url=f"udpout://127.0.0.1:{gcs.address[1]}", speed="fast", alpha="random", seed=5)
    async with MockVehicle(cfg) as vehicle:
        await gcs.wait_for("HEARTBEAT", timeout=2.0)
        arrivals: list[float] = []
        gcs.on_message = lambda m: m.get_type() == "LOCAL_POSITION_NED" and arrivals.append(time.monotonic())
        sent = 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < FUZZ_SECONDS:
            for _ in range(BURST):
                data = _datagram(gcs, rng)
                gcs.send_raw(data)
                sent += bool(data)  # asyncio's sendto sends nothing for empty data
            # Flow control: the next burst waits until the vehicle has taken this one, so the socket buffer
            # never overflows (loopback UDP drops a flood silently when the receiver falls behind, which
            # happens on a loaded machine) and every datagram sent must be counted.
            deadline = time.monotonic() + 1.0
            while vehicle.counters["rx_datagrams"] < sent and time.monotonic() < deadline:
                await asyncio.sleep(0.001)
        await asyncio.sleep(0.1)
        gcs.on_message = None
        taken = vehicle.counters["rx_datagrams"]
        # still alive and answering after the storm
        ack = await gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack == 0
        truth = vehicle.truth()
        counters = vehicle.counters
    assert np.all(np.isfinite(truth.state))
    windows = np.histogram(arrivals, bins=np.arange(t0, t0 + FUZZ_SECONDS + 1e-9, WINDOW_S))[0]
    assert windows.min() > 0, f"telemetry stalled: {windows.tolist()}"
    assert taken == sent, (taken, sent)
    for key in ("rx_malformed", "rx_wrong_target", "rejected_setpoints", "clamped_setpoints",
                "unsupported_commands", "denied_commands", "param_unknown", "param_rejected",
                "statustext_suppressed"):
        assert counters[key] > 0, (key, counters)
    assert counters["rx_handler_errors"] == 0 and counters["tx_errors"] == 0, counters
    assert counters["physics_nonfinite"] == 0
    print(f"\nfuzz: {sent} datagrams in {FUZZ_SECONDS} s, LPN per {WINDOW_S} s window min {windows.min()}, "
          f"counters {counters}")
