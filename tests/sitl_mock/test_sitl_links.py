"""The link layer and the mock's links: framing, TCP, several clients and links, data-link-loss failsafe."""

from __future__ import annotations

import asyncio
import math

import pytest
from conftest import PX4_OFFBOARD, Gcs
from pymavlink.dialects.v20 import common as mavlink

from mavwire import parse_packet
from sitl_mock import MockConfig, MockVehicle, StreamFramer, create_link, link_pair

ACCEPTED, DENIED = 0, 2
LPN = "LOCAL_POSITION_NED"


def _frames(n: int) -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    out = []
    for i in range(n):
        out.append(mav.command_long_encode(1, 1, 400, 0, i, 0, 0, 0, 0, 0, 0).pack(mav))
        mav.seq = (mav.seq + 1) % 256
        out.append(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return out


@pytest.mark.parametrize("chunk", [1, 3, 7, 40, 1000])
def test_a_stream_is_reframed_whatever_the_reads(chunk: int) -> None:
    frames = _frames(5)
    junk = b"\x00\x13garbage"
    stream = frames[0] + junk + b"".join(frames[1:])
    f = StreamFramer()
    out: list[bytes] = []
    for i in range(0, len(stream), chunk):
        out.extend(f.feed(stream[i:i + chunk]))
    good = [c for c in out if c in frames]
    assert good == frames  # every frame whole, in order, none lost to the junk
    assert b"".join(out) == stream  # and nothing invented: the junk comes out as junk chunks


@pytest.mark.parametrize("case", ["one", "two", "junk first", "truncated", "empty", "one and a half"])
def test_parse_packet_finds_what_parse_buffer_finds(case: str) -> None:
    """One parse for a datagram of one message, the same messages as pymavlink's parse_buffer in every case
    (and the same bytes left waiting in the codec)."""
    f = _frames(2)
    data = {"one": f[0], "two": f[0] + f[1], "junk first": b"\x00\x13garbage" + f[2], "truncated": f[1][:7],
            "empty": b"", "one and a half": f[0] + f[1][:9]}[case]
    ours, theirs = mavlink.MAVLink(None), mavlink.MAVLink(None)
    ours.robust_parsing = theirs.robust_parsing = True
    calls, parse_char = [0], ours.parse_char
    ours.parse_char = lambda c: (calls.__setitem__(0, calls[0] + 1), parse_char(c))[1]
    got, want = parse_packet(ours, data), theirs.parse_buffer(data) or []
    assert [m.get_msgbuf() for m in got] == [m.get_msgbuf() for m in want]
    assert [m.get_type() for m in got] == [m.get_type() for m in want]
    assert ours.buf_len() == theirs.buf_len()
    if case in ("one", "two"):
        assert len(got) == (1 if case == "one" else 2) and ours.buf_len() == 0
        assert calls[0] == len(got)  # no last call on an empty buffer


async def test_in_process_pair_carries_bytes_in_order() -> None:
    a, b = link_pair()
    got_a: list[bytes] = []
    got_b: list[bytes] = []
    await a.open(lambda d, ch: got_a.append(d))
    assert not a.send(b"early")  # the other end is not open yet: dropped, as UDP would
    await b.open(lambda d, ch: got_b.append(d))
    for i in range(50):
        assert a.send(bytes([i]))
    b.send(b"back")
    await asyncio.sleep(0.01)
    assert got_b == [bytes([i]) for i in range(50)] and got_a == [b"back"]
    assert a.counters["tx_dropped"] == 1
    await a.close()
    assert not b.send(b"late")
    await b.close()
    with pytest.raises(RuntimeError):
        await a.open(lambda d, ch: None)


async def test_tcp_links_reframe_and_reconnect() -> None:
    server = create_link("tcpin://127.0.0.1:0")
    got: list[bytes] = []
    await server.open(lambda d, ch: got.append(d))
    port = server.local_address[1]
    client = create_link(f"tcpout://127.0.0.1:{port}")
    back: list[bytes] = []
    await client.open(lambda d, ch: back.append(d))
    try:
        async with asyncio.timeout(5.0):
            while not server.channels:
                await asyncio.sleep(0.01)
        frames = _frames(20)
        blob = b"".join(frames)
        for i in range(0, len(blob), 5):  # write in pieces that split frames
            client.send(blob[i:i + 5])
        async with asyncio.timeout(5.0):
            while len(got) < len(frames):
                await asyncio.sleep(0.01)
        assert got == frames
        server.send(frames[0])
        async with asyncio.timeout(5.0):
            while not back:
                await asyncio.sleep(0.01)
        assert back == [frames[0]]
        # the server drops the connection: the client connects again by itself
        for ch in server.channels:
            ch.link._streams[0].transport.abort()  # type: ignore[attr-defined]
        async with asyncio.timeout(5.0):
            while client.counters["reconnects"] < 1 or not server.channels:
                await asyncio.sleep(0.02)
    finally:
        await client.close()
        await server.close()


async def test_udpin_link_belongs_to_its_first_peer_until_it_falls_silent() -> None:
    from mavwire._links import UdpLink

    link = create_link("udpin://127.0.0.1:0", takeover_after_s=0.2)
    assert isinstance(link, UdpLink)
    events: list[tuple[str, bool]] = []
    seen: list[str] = []
    await link.open(lambda d, ch: seen.append(ch.label),
                    on_channel=lambda ch, up: events.append((ch.label, up)))
    loop = asyncio.get_running_loop()
    port = link.local_address[1]
    got: dict[str, list[bytes]] = {"a": [], "b": []}

    class Peer(asyncio.DatagramProtocol):
        def __init__(self, name: str) -> None:
            self.name = name

        def datagram_received(self, data: bytes, addr) -> None:
            got[self.name].append(data)

    ta, _ = await loop.create_datagram_endpoint(lambda: Peer("a"), remote_addr=("127.0.0.1", port))
    tb, _ = await loop.create_datagram_endpoint(lambda: Peer("b"), remote_addr=("127.0.0.1", port))
    try:
        a_label = f"udp 127.0.0.1:{ta.get_extra_info('sockname')[1]}"
        b_label = f"udp 127.0.0.1:{tb.get_extra_info('sockname')[1]}"
        ta.sendto(b"a1")
        await asyncio.sleep(0.02)
        tb.sendto(b"b1")  # within the takeover time: b is answered, a keeps the link
        await asyncio.sleep(0.02)
        assert [ch.label for ch in link.channels] == [a_label]
        link.send(b"telemetry")
        await asyncio.sleep(0.02)
        assert got == {"a": [b"telemetry"], "b": []}
        await asyncio.sleep(0.3)  # a falls silent
        tb.sendto(b"b2")
        await asyncio.sleep(0.02)
        assert [ch.label for ch in link.channels] == [b_label]
        assert events == [(a_label, True), (a_label, False), (b_label, True)]
        assert seen == [a_label, b_label, b_label]
    finally:
        ta.close()
        tb.close()
        await link.close()


async def test_serial_link_reframes_and_survives_a_hang_up() -> None:
    import os
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    link = create_link(f"serial://{os.ttyname(slave)}:115200")
    got: list[bytes] = []
    events: list[bool] = []
    await link.open(lambda d, ch: got.append(d), on_channel=lambda ch, up: events.append(up))
    try:
        frames = _frames(10)
        blob = b"".join(frames)
        for i in range(0, len(blob), 9):
            os.write(master, blob[i:i + 9])
            await asyncio.sleep(0.001)
        async with asyncio.timeout(5.0):
            while len(got) < len(frames):
                await asyncio.sleep(0.01)
        assert got == frames
        assert link.send(frames[0])
        await asyncio.sleep(0.02)
        assert os.read(master, 4096) == frames[0]
        os.close(master)  # the other end goes away: the port is dropped, the link waits to reopen it
        master = -1
        async with asyncio.timeout(5.0):
            while len(events) < 2:
                await asyncio.sleep(0.01)
        assert events[:2] == [True, False]  # then it retries every 0.5 s (a USB radio plugged back in)
    finally:
        await link.close()
        os.close(slave)
        if master >= 0:
            os.close(master)


async def _rate(gcs: Gcs, kind: str, seconds: float) -> float:
    n0 = gcs.received.get(kind, 0)
    await asyncio.sleep(seconds)
    return (gcs.received.get(kind, 0) - n0) / seconds


async def _udp_gcs(port: int) -> tuple[asyncio.DatagramTransport, Gcs]:
    loop = asyncio.get_running_loop()
    tr, gcs = await loop.create_datagram_endpoint(Gcs, remote_addr=("127.0.0.1", port))
    gcs.peer = ("127.0.0.1", port)
    return tr, gcs


def _heartbeat(gcs: Gcs) -> None:
    gcs.send(gcs.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))


async def test_a_second_udpin_client_cannot_take_the_first_ones_telemetry() -> None:
    """Real time, 50 Hz: the client that opened the link keeps its stream while another one talks."""
    cfg = MockConfig(url="udpin://127.0.0.1:0", speed="realtime", rate_hz=50.0)
    async with MockVehicle(cfg) as vehicle:
        tr_a, flyer = await _udp_gcs(vehicle.address[1])
        tr_b, other = await _udp_gcs(vehicle.address[1])
        try:
            _heartbeat(flyer)
            await flyer.wait_for(LPN, timeout=2.0)
            alone = await _rate(flyer, LPN, 1.0)

            async def chatter() -> None:  # the second client: heartbeats, commands, a rate request
                while True:
                    _heartbeat(other)
                    other.send(other.mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1))
                    await asyncio.sleep(0.05)

            talking = asyncio.create_task(chatter())
            try:
                assert await other.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148) == ACCEPTED  # answered
                # its own rate request may not change the stream of the client that holds the link
                assert await other.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 1e6) == DENIED
                shared = await _rate(flyer, LPN, 1.5)
            finally:
                talking.cancel()
            print(f"\nflying client's LOCAL_POSITION_NED: {alone:.1f} Hz alone, {shared:.1f} Hz with a "
                  f"second client talking; the second client got {other.received.get(LPN, 0)} of them")
            assert alone == pytest.approx(50.0, rel=0.1)
            # the stream taken would fall to the 1 Hz the second client asked for (or to nothing); a loaded
            # 2-core machine measured 42.7 Hz against 49 Hz alone in real time, which is the stream kept
            assert shared >= 0.75 * alone
            assert other.received.get(LPN, 0) == 0 and other.received.get("PARAM_VALUE", 0) > 10
            assert other.received.get("AUTOPILOT_VERSION", 0) == 1
        finally:
            tr_a.close()
            tr_b.close()


async def test_each_link_has_its_own_stream_rates() -> None:
    """Two links (a ground station on TCP, an offboard computer on UDP), two telemetry schedules."""
    async with MockVehicle(MockConfig(links=("udpin://127.0.0.1:0", "tcpin://127.0.0.1:0"), speed="realtime",
                                      rate_hz=50.0)) as vehicle:
        assert [ep.mode for ep in vehicle.config.endpoints] == ["udpin", "tcpin"]
        assert vehicle.client_urls[1] == f"tcpout://127.0.0.1:{vehicle.addresses[1][1]}"
        tr, flyer = await _udp_gcs(vehicle.address[1])
        gcs_link = create_link(vehicle.client_urls[1])
        decoder = mavlink.MAVLink(None)
        on_tcp: list[str] = []
        acks: list[int] = []

        def tcp_rx(data: bytes, ch) -> None:
            for m in decoder.parse_buffer(data) or []:
                on_tcp.append(m.get_type())
                if m.get_type() == "COMMAND_ACK":
                    acks.append(m.result)

        await gcs_link.open(tcp_rx)
        try:
            _heartbeat(flyer)
            await flyer.wait_for(LPN, timeout=2.0)
            mav = mavlink.MAVLink(None, srcSystem=254, srcComponent=190)
            async with asyncio.timeout(5.0):
                while not gcs_link.channels:
                    await asyncio.sleep(0.01)
            gcs_link.send(mav.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 32, 2e5,
                                                  0, 0, 0, 0, 0).pack(mav))  # 5 Hz on the TCP link only
            async with asyncio.timeout(5.0):
                while not acks:
                    await asyncio.sleep(0.01)
            assert acks == [ACCEPTED] and "COMMAND_ACK" not in flyer.received  # answered on its own link
            n0 = on_tcp.count(LPN)
            udp_rate = await _rate(flyer, LPN, 1.0)
            tcp_rate = on_tcp.count(LPN) - n0
            assert udp_rate == pytest.approx(50.0, rel=0.1)
            assert 3 <= tcp_rate <= 7
            assert "HEARTBEAT" in on_tcp  # both links get the vehicle's heartbeat
        finally:
            await gcs_link.close()
            tr.close()


async def test_datalink_loss_failsafe_lands_after_the_offboard_loss(gcs: Gcs) -> None:
    """Offboard stops talking in flight: COM_OF_LOSS_T -> Hold, then COM_DL_LOSS_T of silence -> Land."""
    cfg = MockConfig(url=f"udpout://127.0.0.1:{gcs.address[1]}", speed="fast", rate_hz=100.0, alpha="fixed",
                     fast_idle_s=0.002, datalink_loss_timeout_s=10.0)
    async with MockVehicle(cfg) as vehicle:
        await gcs.wait_for("HEARTBEAT")
        gcs.send(gcs.mav.param_set_encode(1, 1, b"COM_DL_LOSS_T", 3.0, mavlink.MAV_PARAM_TYPE_REAL32))
        assert (await gcs.wait_for("PARAM_VALUE")).param_value == 3.0
        assert await gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED

        def answer(m) -> None:  # a pilot: a setpoint per sample, a heartbeat per second of vehicle time
            if m.get_type() == LPN:
                gcs.velocity(0.0, 0.0, -1.0)
                if m.time_boot_ms % 1000 < 10:
                    _heartbeat(gcs)

        gcs.on_message = answer
        gcs.velocity(0.0, 0.0, -1.0)
        async with asyncio.timeout(10.0):
            while vehicle.truth().time_s < 1.2:
                await asyncio.sleep(0.005)
        assert await gcs.set_mode(PX4_OFFBOARD) == ACCEPTED
        async with asyncio.timeout(10.0):
            while vehicle.truth().state[6] > -2.0:
                await asyncio.sleep(0.005)
        modes = []  # the pilot dies: from now on only listen

        def watch(m) -> None:
            if m.get_type() == "STATUSTEXT":
                modes.append((vehicle.truth().time_s, m.text))

        gcs.on_message = watch
        async with asyncio.timeout(20.0):
            while vehicle.truth().armed:
                await asyncio.sleep(0.01)
        truth = vehicle.truth()
        t_quiet = vehicle._sim._last_link_s
        assert vehicle.counters["datalink_failsafes"] == 1 and vehicle.counters["failsafes"] == 2
        (fired_s, silence_s, action), = vehicle._sim.datalink_losses
    texts = [t for _, t in modes]
    print(f"\ndata-link loss: last message at {t_quiet:.2f} s, failsafe at {fired_s:.2f} s "
          f"({silence_s:.2f} s of silence, COM_DL_LOSS_T 3 s): {action}; then {texts}")
    assert any("offboard lost" in t for t in texts)  # COM_OF_LOSS_T came first (Hold by default)
    assert action == "Land" and silence_s == pytest.approx(3.0, abs=0.02)
    assert fired_s - t_quiet == pytest.approx(3.0, abs=0.02)
    assert any("data link lost" in t for t in texts) and any("landed" in t for t in texts)
    assert truth.landed_state == "ON_GROUND" and not truth.armed and truth.state[6] == 0.0
    assert math.isfinite(truth.state[4])
