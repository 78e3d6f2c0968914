"""The ``sitl-mock`` command and the synchronous helper."""

from __future__ import annotations

import os
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_mock import MockConfig, run_in_thread
from sitl_mock.cli import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("argv, words", [
    (["--rate", "0"], "--rate must be"),
    (["--rate", "abc"], "--rate"),
    (["--url", "udpin://10.1.2.3:14540"], "loopback"),
    (["--url", "udp://:14540"], "--url must be"),
    (["--model", "hexacopter"], "unknown vehicle"),
    (["--model", "missing.json"], "cannot read"),
    (["--alpha", "fixed:1,2"], "entries"),
    (["--failsafe", "rtl"], "failsafe"),
    (["--speed", "warp"], "speed"),
    (["--offboard-loss-timeout", "-1"], "--offboard-loss-timeout must be"),
    (["--datalink-loss-action", "rtl"], "--datalink-loss-action"),
    (["--datalink-loss-timeout", "0"], "--datalink-loss-timeout must be"),
    (["--url", "udpin://127.0.0.1:0", "--url", "tcpin://10.0.0.1:5760"], "loopback"),
    (["--url", "serial://ttyUSB0:57600"], "--url must be"),
    (["--bogus"], "unrecognized"),
    # the multirotor flies --airframe: a --model would go unused, so it is refused, whatever it names
    (["--plant", "multirotor", "--model", "quadrotor"], "--model applies to the linear plant"),
    (["--plant", "multirotor", "--model=mr_model.json"], "--model applies to the linear plant"),
    (["--model", "px4", "--plant", "multirotor"], "--model applies to the linear plant"),
    # without --model the multirotor passes that check: the next one speaks
    (["--plant", "multirotor", "--alpha", "fixed:1,2"], "entries"),
])
def test_bad_input_is_one_line_and_exit_code_2(argv, words, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("sitl-mock: error:") and words in err, err


def _readline(proc: subprocess.Popen, timeout: float) -> str:
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    assert sel.select(timeout), "no output from sitl-mock"
    return proc.stdout.readline()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_python_m_sitl_mock_runs_until_a_signal(sig, tmp_path) -> None:
    log = tmp_path / "log.csv"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    argv = [sys.executable, "-m", "sitl_mock", "--url", "udpin://127.0.0.1:0", "--speed", "fast",
            "--log", str(log)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=tmp_path)
    try:
        line = _readline(proc, 15.0)
        assert line.startswith("sitl-mock: px4 model, listening on 127.0.0.1:"), line
        port = int(line.split("listening on 127.0.0.1:")[1].split()[0])
        assert f"udpout://127.0.0.1:{port}" in line
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.settimeout(3.0)
            mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
            hb = mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            sock.sendto(hb.pack(mav), ("127.0.0.1", port))
            msgs = mavlink.MAVLink(None).parse_buffer(sock.recv(65535))
            assert msgs and msgs[0].get_srcSystem() == 1 and msgs[0].get_srcComponent() == 1
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=10.0)
        assert proc.returncode == 0, err
        assert out == "" and "Traceback" not in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert log.read_text().startswith("time_s,vn_m_s")


def test_python_m_sitl_mock_bad_input() -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    res = subprocess.run([sys.executable, "-m", "sitl_mock", "--failsafe", "explode"], capture_output=True,
                         text=True, env=env, timeout=30)
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.count("\n") == 1 and "failsafe" in res.stderr


def test_run_in_thread_for_synchronous_callers() -> None:
    cfg = MockConfig(url="udpin://127.0.0.1:0", speed="realtime")
    with run_in_thread(cfg) as vehicle:
        host, port = vehicle.address
        t0 = time.monotonic()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.settimeout(3.0)
            mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
            cmd = mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            sock.sendto(cmd.pack(mav), (host, port))
            decoder = mavlink.MAVLink(None)
            deadline = time.monotonic() + 3.0
            ack = None
            while ack is None and time.monotonic() < deadline:
                for m in decoder.parse_buffer(sock.recv(65535)) or []:
                    if m.get_type() == "COMMAND_ACK":
                        ack = m
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert (ack.target_system, ack.target_component) == (255, 190)
        time.sleep(1.0)
        truth = vehicle.truth()
        elapsed = time.monotonic() - t0
        assert truth.armed and truth.mode == "AUTO.LOITER"
        assert truth.time_s == pytest.approx(elapsed, abs=0.15)  # real time
    assert not any(t.name == "sitl-mock" for t in threading.enumerate())
