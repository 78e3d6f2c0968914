"""The link layer's promises, counted: reconnects, bytes and packets, a bounded send backlog that drops whole
messages and loses nothing it took, the URL grammar's port range and loopback rule."""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import tty

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavwire import Endpoint
from mavwire._links import MAX_BACKLOG_BYTES, SerialLink, TcpClientLink, UdpLink
from sitl_mock import create_link, link_pair, parse_url

QUICK_S = 0.02  # reconnect / reopen period of the links built here, s
WAIT_S = 5.0  # a guard against a hang, never a measured duration


def _frames(n: int) -> list[bytes]:
    """``n`` distinct MAVLink frames (COMMAND_LONG, the index in param1)."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    out = []
    for i in range(n):
        out.append(mav.command_long_encode(1, 1, 400, 0, i, 0, 0, 0, 0, 0, 0).pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return out


async def _until(predicate, what: str) -> None:
    """Yield to the event loop until ``predicate()`` holds (fails after WAIT_S)."""
    try:
        async with asyncio.timeout(WAIT_S):
            while not predicate():
                await asyncio.sleep(0.005)
    except TimeoutError:
        pytest.fail(f"timed out waiting for {what}")


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _message(i: int, size: int) -> bytes:
    """A message of ``size`` bytes that cannot be mistaken for another (its index repeated)."""
    stamp = f"<{i:06d}>".encode()
    return (stamp * (size // len(stamp) + 1))[:size]


# --- the URL grammar ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["udpin", "udpout", "tcpin", "tcpout"])
def test_every_port_from_1_to_65535_is_accepted_and_65536_is_not(mode: str) -> None:
    for port in (1, 65535):
        assert parse_url(f"{mode}://127.0.0.1:{port}").port == port
    with pytest.raises(ValueError, match="port"):
        parse_url(f"{mode}://127.0.0.1:65536")


def test_port_0_means_a_free_port_where_this_side_listens_only() -> None:
    for mode in ("udpin", "tcpin"):
        assert parse_url(f"{mode}://127.0.0.1:0").port == 0
    for mode in ("udpout", "tcpout"):
        with pytest.raises(ValueError, match="port"):
            parse_url(f"{mode}://127.0.0.1:0")


def test_a_host_beyond_this_machine_needs_allow_remote_and_a_destination_is_never_0_0_0_0() -> None:
    for url in ("udpout://192.168.1.10:14540", "tcpin://10.0.0.1:5760", "udpin://0.0.0.0:14540"):
        with pytest.raises(ValueError, match="loopback"):
            parse_url(url)
        assert parse_url(url, allow_remote=True).url == url
    for url in ("udpout://0.0.0.0:14540", "tcpout://0.0.0.0:5760"):
        with pytest.raises(ValueError, match="destination"):
            parse_url(url, allow_remote=True)


async def test_a_udpout_link_to_this_machine_binds_the_loopback_interface_only() -> None:
    link = create_link("udpout://127.0.0.1:14999")
    await link.open(lambda d, ch: None)
    try:
        assert link.local_address[0] == "127.0.0.1"
    finally:
        await link.close()


# --- bytes and packets counted ------------------------------------------------------------------------------
async def test_an_in_process_pair_counts_what_it_sends_receives_and_drops() -> None:
    a, b = link_pair()
    got: list[bytes] = []
    await a.open(lambda d, ch: None)
    await b.open(lambda d, ch: got.append(d))
    payloads = [bytes(range(n)) for n in (1, 7, 40, 255)]
    for p in payloads:
        assert a.send(p)
    await _until(lambda: len(got) == len(payloads), "the packets")
    total = sum(map(len, payloads))
    assert (a.counters["tx_bytes"], a.counters["tx_dropped"]) == (total, 0)
    assert (b.counters["rx_bytes"], b.counters["rx_packets"]) == (total, len(payloads))
    await b.close()
    assert not a.send(b"after the other end closed") and not a.send(b"again")
    assert a.counters["tx_dropped"] == 2 and a.counters["tx_bytes"] == total
    await a.close()


async def test_udp_replies_to_an_address_are_counted_sent_or_dropped() -> None:
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    link = create_link("udpin://127.0.0.1:0")
    try:
        assert isinstance(link, UdpLink)
        await link.open(lambda d, ch: None)
        assert link.send(b"x" * 33, to=peer.getsockname())
        assert (link.counters["tx_bytes"], link.counters["tx_dropped"]) == (33, 0)
        await link.close()
        assert not link.send(b"y" * 50, to=peer.getsockname())  # closed: dropped, counted once
        assert (link.counters["tx_bytes"], link.counters["tx_dropped"]) == (33, 1)
    finally:
        peer.close()
        await link.close()


async def test_a_tcp_server_counts_the_bytes_and_frames_it_receives_and_feeds_every_client() -> None:
    server = create_link("tcpin://127.0.0.1:0")
    got: list[bytes] = []
    await server.open(lambda d, ch: got.append(d))
    port = server.local_address[1]
    clients = [create_link(f"tcpout://127.0.0.1:{port}") for _ in range(2)]
    heard: list[list[bytes]] = [[], []]
    try:
        for c, box in zip(clients, heard, strict=True):
            await c.open(lambda d, ch, box=box: box.append(d))
        await _until(lambda: len(server.channels) == 2 and all(c.channels for c in clients), "two clients")
        assert server.counters["channels_opened"] == 2
        frames = _frames(12)
        blob = b"".join(frames)
        for i in range(0, len(blob), 11):  # pieces that split frames
            assert clients[0].send(blob[i:i + 11])
        await _until(lambda: len(got) == len(frames), "the frames")
        assert got == frames
        assert (server.counters["rx_bytes"], server.counters["rx_packets"]) == (len(blob), len(frames))
        assert clients[0].counters["tx_bytes"] == len(blob)
        assert server.send(frames[3])  # telemetry: every connected client gets it
        await _until(lambda: all(heard), "telemetry on both clients")
        assert heard == [[frames[3]], [frames[3]]]
    finally:
        for c in clients:
            await c.close()
        await server.close()


# --- reconnects ---------------------------------------------------------------------------------------------
async def test_tcpout_waits_for_a_server_that_is_not_there_yet_and_counts_each_reconnect() -> None:
    port = _free_tcp_port()
    client = TcpClientLink(Endpoint("tcpout", "127.0.0.1", port), reconnect_s=QUICK_S)
    await client.open(lambda d, ch: None)
    server = create_link(f"tcpin://127.0.0.1:{port}")
    try:
        await _until(lambda: client.last_error is not None, "a refused connection")
        assert client.channels == []
        await server.open(lambda d, ch: None)  # the server comes up: the first connection, no reconnect
        await _until(lambda: client.channels and server.channels, "the first connection")
        assert client.counters["reconnects"] == 0 and client.last_error is None
        for n in (1, 2):  # the server drops the connection: the client connects again, and counts it
            server._streams[0].transport.abort()  # type: ignore[attr-defined]
            await _until(lambda n=n: client.counters["reconnects"] == n and server.channels, f"reconnect {n}")
        assert client.counters["channels_opened"] == 3
        assert client.send(b"still there")
    finally:
        await client.close()
        await server.close()


async def test_a_serial_port_that_comes_back_is_reopened_and_counted(tmp_path) -> None:
    """The device path (a link to a pseudo-terminal, as udev names a USB radio) goes away and comes back."""
    master1, slave1 = os.openpty()
    master2, slave2 = os.openpty()
    for fd in (slave1, slave2):
        tty.setraw(fd)
    device = tmp_path / "ttyRADIO"
    device.symlink_to(os.ttyname(slave1))
    link = SerialLink(parse_url(f"serial://{device}:57600"), reopen_s=QUICK_S)
    events: list[bool] = []
    got: list[bytes] = []
    await link.open(lambda d, ch: got.append(d), on_channel=lambda ch, up: events.append(up))
    try:
        assert events == [True] and link.counters["reconnects"] == 0
        device.unlink()
        device.symlink_to(os.ttyname(slave2))  # the path names another device from now on
        os.close(master1)  # unplugged: the port is dropped, then opened again at its path
        master1 = -1
        await _until(lambda: len(events) == 3, "the port reopened")
        assert events == [True, False, True]
        assert link.counters["reconnects"] == 1
        frame = _frames(1)[0]
        os.write(master2, frame)
        await _until(lambda: got, "a frame on the reopened port")
        assert got == [frame]
    finally:
        await link.close()
        for fd in (master1, slave1, master2, slave2):
            if fd >= 0:
                os.close(fd)


# --- the send backlog ---------------------------------------------------------------------------------------
async def test_a_serial_backlog_holds_one_bound_of_bytes_drops_whole_messages_and_loses_none() -> None:
    """Messages of the bound's size to a port nobody reads: the first is taken (part written, the rest
    queued), the next dropped and counted; once read, the port carries exactly the bytes taken, in order,
    and takes a message of that size again."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    link = create_link(f"serial://{os.ttyname(slave)}:115200")
    await link.open(lambda d, ch: None)
    received = bytearray()

    def drained(size: int) -> bool:
        """Read what the port holds; True once ``size`` bytes were read."""
        with contextlib.suppress(BlockingIOError):
            received.extend(os.read(master, 65536))
        return len(received) >= size

    try:
        for round_ in range(2):
            received.clear()
            first, second = (_message(2 * round_ + k, MAX_BACKLOG_BYTES) for k in (0, 1))
            assert link.send(first), f"round {round_}: the first message was not taken"
            assert not link.send(second)
            assert link.counters["tx_dropped"] == round_ + 1
            await _until(lambda first=first: drained(len(first)), "the port drained")
            drained(len(first))
            assert bytes(received) == first  # nothing lost, nothing written twice
        assert link.counters["tx_bytes"] == 2 * MAX_BACKLOG_BYTES
    finally:
        await link.close()
        os.close(master)
        os.close(slave)


async def test_a_tcp_peer_that_stops_reading_gets_whole_messages_up_to_the_bound_and_then_drops() -> None:
    server = create_link("tcpin://127.0.0.1:0")
    await server.open(lambda d, ch: None)
    reader, writer = await asyncio.open_connection("127.0.0.1", server.local_address[1])
    try:
        await _until(lambda: server.channels, "the connection")
        writer.transport.pause_reading()  # the peer stops reading
        size, taken = 1000, []
        for i in range(30_000):  # 30 MB at most: far beyond any socket buffer
            msg = _message(i, size)
            if not server.send(msg):
                break
            taken.append(msg)
        else:
            pytest.fail("30 MB taken by a peer that does not read: the backlog is not bounded")
        assert server.counters["tx_dropped"] == 1 and server.counters["tx_bytes"] == size * len(taken)
        stream = server._streams[0].transport  # type: ignore[attr-defined]
        assert stream.get_write_buffer_size() <= MAX_BACKLOG_BYTES + size
        writer.transport.resume_reading()
        data = await asyncio.wait_for(reader.readexactly(size * len(taken)), WAIT_S)
        assert data == b"".join(taken)  # whole messages, in order, none lost
    finally:
        writer.close()
        await server.close()


async def test_udpin_keeps_reply_channels_for_a_bounded_number_of_peers_the_oldest_forgotten_first() -> None:
    link = UdpLink(parse_url("udpin://127.0.0.1:0"), max_peers=2)
    seen: list[tuple[bytes, object]] = []
    await link.open(lambda d, ch: seen.append((d, ch)))
    port = link.local_address[1]
    peers = {name: socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for name in "abcd"}
    try:
        for name in "abcdb":  # a holds the link; b, c, d are answered; b again after c and d
            n = len(seen)
            peers[name].sendto(name.encode(), ("127.0.0.1", port))
            await _until(lambda n=n: len(seen) > n, f"{name}'s datagram")
            await asyncio.sleep(0.01)  # the next peer is heard later on the loop's clock
        channel = [ch for _, ch in seen]
        assert [d for d, _ in seen] == [b"a", b"b", b"c", b"d", b"b"]
        assert link.channels == [channel[0]]  # the first peer keeps the telemetry
        assert channel[4] is not channel[1]  # b was forgotten (the least recently heard of b, c) ...
        peers["d"].sendto(b"d", ("127.0.0.1", port))
        await _until(lambda: len(seen) == 6, "d's second datagram")
        assert seen[5][1] is channel[3]  # ... while d, heard after it, was kept
    finally:
        for s in peers.values():
            s.close()
        await link.close()
