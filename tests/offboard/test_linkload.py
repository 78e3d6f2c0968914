"""The serial-line load of a flight's streams; ``offboard fly`` and ``excite`` warn of a slow line."""

import math
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from offboard import EchoCheck, FlightConfig
from offboard.transports._linkload import PX4_SHARE, frame_bytes, serial_load, serial_load_warning


def _packed(name):
    """The length of a real MAVLink 2 frame of message ``name``, every field 1 (no trailing zero is cut)."""
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    cls = mavlink2.mavlink_map[getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")]
    assert not any(cls.array_lengths)  # these messages hold numbers only
    return len(cls(*[1] * len(cls.fieldnames)).pack(mav))


NAMES = ("LOCAL_POSITION_NED", "ATTITUDE", "POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_LOCAL_NED",
         "HEARTBEAT")


@pytest.mark.parametrize("name", NAMES)
def test_frame_sizes_are_those_of_real_frames(name):
    assert frame_bytes(name) == _packed(name)


def test_57600_baud_at_100_hz_is_warned_with_the_load_of_each_direction():
    """The README's "57600 is too slow for 100 Hz", as figures: 8N1 carries baud/10 bytes/s each way."""
    echo = EchoCheck().rate_hz
    down = 100 * (_packed("LOCAL_POSITION_NED") + _packed("ATTITUDE")) + echo * _packed(
        "POSITION_TARGET_LOCAL_NED") + _packed("HEARTBEAT")
    up = 100 * _packed("SET_POSITION_TARGET_LOCAL_NED") + _packed("HEARTBEAT")
    text = serial_load_warning("serial:///dev/ttyUSB0:57600", 100.0, echo)
    assert text is not None
    assert text.startswith("serial link at 57600 baud (about 5760 bytes/s each way, 8N1) too slow for "
                           "--rate 100: ")
    assert f"need about {down:.0f} bytes/s ({100 * down / 5760:.0f} %" in text
    assert f"the setpoints {up:.0f} bytes/s ({100 * up / 5760:.0f} %)" in text
    # the echo alone takes more than PX4's half of this line: no --rate helps, only a faster line
    assert text.endswith("use a faster line (921600 baud on a UART)")
    for url in ("serial:///dev/ttyUSB0:921600", "serial_flowcontrol:///dev/ttyUSB0:921600",
                "udpin://0.0.0.0:14540", "tcpout://127.0.0.1:5760"):
        assert serial_load_warning(url, 100.0, echo) is None, url


@pytest.mark.parametrize("baud", [115200, 230400, 460800])
def test_the_rate_the_warning_suggests_fits_and_the_next_does_not(baud):
    echo = EchoCheck().rate_hz
    text = serial_load_warning(f"serial:///dev/ttyS1:{baud}", 250.0, echo)
    assert text is not None
    suggested = int(text.rsplit("--rate ", 1)[1].split()[0])
    assert suggested == math.floor(serial_load(baud, 250.0, echo).max_rate_hz)
    share = serial_load(baud, suggested, echo).share
    assert share <= PX4_SHARE < serial_load(baud, suggested + 1, echo).share
    assert serial_load_warning(f"serial:///dev/ttyS1:{baud}", suggested, echo) is None


@pytest.mark.parametrize("command", ["fly", "excite"])
def test_the_command_warns_before_it_opens_the_line(command, tmp_path):
    """The warning comes first; then the line (absent here) cannot be opened: exit 4, nothing flown."""
    device = tmp_path / "no-such-tty"
    p = subprocess.run([sys.executable, "-m", "offboard", command, "--url", f"serial://{device}:57600",
                        "--quiet"], capture_output=True, text=True, timeout=120)
    lines = p.stderr.strip().splitlines()
    expected = serial_load_warning(f"serial://{device}:57600", FlightConfig().rate_hz, EchoCheck().rate_hz)
    assert p.returncode == 4 and len(lines) == 2, p.stderr
    assert lines[0] == f"offboard: warning: {expected}"
    assert lines[1].startswith("offboard: no link: cannot open")
