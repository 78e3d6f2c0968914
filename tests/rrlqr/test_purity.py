"""The numerical core imports no I/O stack (STYLE.md: rooms with one purpose)."""

import subprocess
import sys


def test_core_imports_no_mavlink_asyncio_or_plotting():
    code = (
        "import sys, rrlqr, rrlqr.vehicles, rrlqr.examples, trajectories\n"
        "bad = [m for m in ('pymavlink', 'mavsdk', 'asyncio', 'matplotlib', 'cvxpy', 'sitl_mock', 'offboard')"
        " if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
