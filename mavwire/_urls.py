"""The URL grammar of every link: MAVSDK's forms, parsed once for the vehicle and the ground station.

======================================  ==================================================================
``udpin://HOST:PORT``                   bind HOST:PORT (port 0: a free port), answer whoever speaks
``udpout://HOST:PORT``                  bind an ephemeral port, send to HOST:PORT
``tcpin://HOST:PORT``                   listen on HOST:PORT (port 0: a free port), one channel per client
``tcpout://HOST:PORT``                  connect to HOST:PORT, reconnect every 0.5 s when the link drops
``serial:///dev/ttyXXX[:BAUD]``         a serial port (telemetry radio, companion UART); BAUD default 57600
``serial_flowcontrol:///dev/ttyXXX:B``  the same with RTS/CTS hardware flow control
======================================  ==================================================================

(MAVSDK's ``Mavsdk::add_any_connection``; the serial form as MAVSDK's ``CliArg`` parses it.) Parsing needs
no socket: a command line checks a URL before anything is opened.
"""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass
from typing import Literal

__all__ = ["DEFAULT_BAUD", "Endpoint", "parse_url"]

Mode = Literal["udpin", "udpout", "tcpin", "tcpout", "serial", "inproc"]

#: Default baud rate of ``serial://`` without one (the SiK telemetry radios' default).
DEFAULT_BAUD = 57600


@dataclass(frozen=True)
class Endpoint:
    """Where a link talks, from a MAVSDK-style URL (see :func:`parse_url`).

    Attributes
    ----------
    mode : {"udpin", "udpout", "tcpin", "tcpout", "serial", "inproc"}
        The scheme (``serial_flowcontrol`` is ``serial`` with ``flow_control``).
    host : str
        IPv4 address (network modes; ``localhost`` is stored as ``127.0.0.1``), else ``""``.
    port : int
        UDP/TCP port (network modes; 0 asks for a free port when listening), else 0.
    device : str
        Serial device path (serial mode), else ``""``.
    baud : int
        Serial baud rate, bit/s (serial mode), else 0.
    flow_control : bool
        RTS/CTS hardware flow control (serial mode).
    """

    mode: Mode
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    flow_control: bool = False

    @property
    def url(self) -> str:
        """The URL in MAVSDK's form."""
        if self.mode == "serial":
            return f"{'serial_flowcontrol' if self.flow_control else 'serial'}://{self.device}:{self.baud}"
        if self.mode == "inproc":
            return "inproc://"
        return f"{self.mode}://{self.host}:{self.port}"

    @property
    def is_stream(self) -> bool:
        """True for byte-stream links (TCP, serial), which are re-framed."""
        return self.mode in ("tcpin", "tcpout", "serial")

    @property
    def listens(self) -> bool:
        """True when this side waits for the other to speak or connect first (udpin, tcpin)."""
        return self.mode in ("udpin", "tcpin")


_NET_URL = re.compile(r"^(udpin|udpout|tcpin|tcpout)://([^:/\s]+):(\d{1,5})$")
_SERIAL_URL = re.compile(r"^(serial|serial_flowcontrol)://(/[^:\s]+|COM\d+)(?::(\d{1,8}))?$")
_FORMS = ("udpin://HOST:PORT, udpout://HOST:PORT, tcpin://HOST:PORT, tcpout://HOST:PORT, "
          "serial:///dev/DEVICE:BAUD or serial_flowcontrol:///dev/DEVICE:BAUD")


def parse_url(url: str, *, allow_remote: bool = False) -> Endpoint:
    """Parse a link URL in MAVSDK's grammar.

    Parameters
    ----------
    url : str
        ``udpin://HOST:PORT``, ``udpout://HOST:PORT``, ``tcpin://HOST:PORT``, ``tcpout://HOST:PORT`` (HOST an
        IPv4 address or ``localhost``), ``serial:///dev/DEVICE[:BAUD]`` or
        ``serial_flowcontrol:///dev/DEVICE[:BAUD]`` (BAUD in bit/s, default 57600; MAVSDK also takes a
        Windows ``COMn`` in place of the path).
    allow_remote : bool
        Accept a host that is not a loopback address (a real vehicle, a ground station on the network,
        ``0.0.0.0`` to listen on every interface).

    Returns
    -------
    Endpoint

    Raises
    ------
    ValueError
        Another scheme or form, a port outside 0..65535 (0 only where this side listens), a baud rate of
        0, an ``udpout``/``tcpout`` destination ``0.0.0.0``, or a non-loopback host without
        ``allow_remote``.

    Examples
    --------
    >>> parse_url("tcpin://127.0.0.1:5760").mode
    'tcpin'
    >>> parse_url("serial:///dev/ttyUSB0:921600").baud
    921600
    """
    text = url.strip() if isinstance(url, str) else ""
    m = _SERIAL_URL.match(text)
    if m is not None:
        baud = DEFAULT_BAUD if m.group(3) is None else int(m.group(3))
        if baud <= 0:
            raise ValueError(f"serial baud rate must be > 0, got {baud}")
        return Endpoint("serial", device=m.group(2), baud=baud, flow_control=m.group(1) != "serial")
    m = _NET_URL.match(text)
    if m is None:
        raise ValueError(f"URL must be {_FORMS}, got {url!r}")
    mode, host, port = m.group(1), m.group(2), int(m.group(3))
    listens = mode in ("udpin", "tcpin")
    if port > 65535 or (port == 0 and not listens):
        raise ValueError(f"port must be in 1..65535 (0 allowed for udpin and tcpin only), got {port}")
    if host == "localhost":
        host = "127.0.0.1"
    try:
        addr = ipaddress.IPv4Address(host)
    except ValueError:
        raise ValueError(f"host must be an IPv4 address or 'localhost', got {host!r}") from None
    if not listens and addr.is_unspecified:
        raise ValueError(f"{mode} needs a destination host, not 0.0.0.0")
    if not addr.is_loopback and not allow_remote:
        raise ValueError(f"host {host} is not a loopback address; pass allow_remote to talk beyond "
                         "this machine")
    return Endpoint(mode, host, port)  # type: ignore[arg-type]
