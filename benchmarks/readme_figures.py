"""The README's timing figures, measured as a user meets them: whole commands, wall clock, this machine.

Run by hand from the repository root (with the package installed):
    python benchmarks/readme_figures.py [--skip-realtime] [--suite]
Prints, with the machine (cores, CPU model) and the load average before and after:
* ``offboard fly`` (the README's main job: the embedded mock in real time), wall time of the whole command;
* ``offboard fly --fast`` (lockstep), wall time and the vehicle's own seconds (first to last row of the flight
  log, take-off and landing included) per wall second;
* ``sitl-mock --url tcpin://127.0.0.1:PORT --speed fast`` with ``offboard fly --url tcpout://...``: the
  flight's wall time over loopback TCP, and vehicle seconds per wall second;
* an in-process flight (``sitl_mock.link_pair``, no socket): wall time;
* with ``--suite``, the README's test command (``python -m pytest -q -n auto --dist worksteal``), wall time.
Every flight is the default figure-8 (12 s period, 2 m up); a command that does not exit 0 says so (its
exit code is printed).
"""
from __future__ import annotations

import argparse
import asyncio
import csv
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} cores, {model}, Python {platform.python_version()}"


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def _vehicle_seconds(log: Path) -> float:
    """Vehicle time covered by a flight log (s): last minus first finite ``vehicle_time_s``."""
    with log.open() as fh:
        times = [float(r["vehicle_time_s"]) for r in csv.DictReader(fh) if r.get("vehicle_time_s")]
    times = [t for t in times if t == t]
    return times[-1] - times[0] if len(times) > 1 else float("nan")


def _run(cmd: list[str], **kw) -> tuple[float, int, str]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, **kw)
    return time.perf_counter() - t0, proc.returncode, proc.stdout


def _rms(out: str) -> str:
    try:
        return f"RMS {json.loads(out.strip().splitlines()[-1])['rms_position_error_m']:.4f} m"
    except (ValueError, KeyError, IndexError):
        return "RMS n/a"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_listening(port: int, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise RuntimeError(f"sitl-mock did not listen on {port} within {timeout_s} s")


def _in_process() -> float:
    from offboard import Flight, PymavlinkTransport, TrackingController
    from rrlqr import design
    from rrlqr.vehicles import px4
    from sitl_mock import MockConfig, MockVehicle, link_pair
    from trajectories import Figure8

    vehicle = px4()
    gain = design(vehicle.model, vehicle.weights, form="closed", mu=vehicle.mu, method="doubling").K
    figure8 = Figure8(period_s=12.0, amplitude_x_m=2.0, amplitude_y_m=1.0, altitude_m=2.0, laps=1)

    async def main() -> bool:
        vehicle_end, pilot_end = link_pair()
        async with MockVehicle(MockConfig(links=(vehicle_end,), model=vehicle, speed="fast")):
            flight = Flight(PymavlinkTransport(pilot_end), TrackingController(vehicle, gain, figure8))
            return (await flight.run()).completed

    t0 = time.perf_counter()
    ok = asyncio.run(main())
    wall = time.perf_counter() - t0
    return wall if ok else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-realtime", action="store_true", help="skip the real-time flight (about 30 s)")
    ap.add_argument("--suite", action="store_true", help="also time the README's test command")
    args = ap.parse_args()
    py = sys.executable
    print(f"machine: {_machine()}; load average {_load()}")
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "fly.csv"
        if not args.skip_realtime:
            wall, rc, out = _run([py, "-m", "offboard", "fly", "--json", "--log", str(log)])
            print(f"offboard fly (real time): {wall:.1f} s wall, exit {rc}, vehicle "
                  f"{_vehicle_seconds(log):.1f} s, {_rms(out)}")
        wall, rc, out = _run([py, "-m", "offboard", "fly", "--fast", "--json", "--log", str(log)])
        vs = _vehicle_seconds(log)
        print(f"offboard fly --fast: {wall:.1f} s wall, exit {rc}, vehicle {vs:.1f} s: {vs / wall:.1f}x real "
              f"time (whole command, start-up included), {_rms(out)}")
        port = _free_port()
        mock = subprocess.Popen([py, "-m", "sitl_mock", "--url", f"tcpin://127.0.0.1:{port}", "--speed",
                                 "fast", "--rate", "100"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            _wait_listening(port)
            wall, rc, out = _run([py, "-m", "offboard", "fly", "--url", f"tcpout://127.0.0.1:{port}",
                                  "--json", "--log", str(log)])
            vs = _vehicle_seconds(log)
            print(f"sitl-mock --speed fast over TCP + offboard fly --url tcpout: {wall:.1f} s wall, "
                  f"exit {rc}, vehicle {vs:.1f} s: {vs / wall:.1f}x real time, {_rms(out)}")
        finally:
            mock.terminate()
            mock.wait(timeout=10)
    print(f"in-process flight (link_pair, fast): {_in_process():.1f} s wall")
    if args.suite:
        wall, rc, out = _run([py, "-m", "pytest", "-q", "-n", "auto", "--dist", "worksteal", "-p",
                              "no:cacheprovider"])
        tail = out.strip().splitlines()[-1] if out.strip() else ""
        print(f"test suite: {wall / 60:.1f} min wall, exit {rc}: {tail}")
    print(f"load average after: {_load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
