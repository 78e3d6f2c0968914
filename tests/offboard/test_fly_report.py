"""What `offboard fly` reports: the gain, a summary of only what happened, the flight picture (issue 10)."""

import itertools
import json
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from offboard import LOG_COLUMNS
from rrlqr import DEFAULT_MU, design
from rrlqr.vehicles import STATE_LABELS, px4
from sitl_mock import MockConfig, MockVehicle

SHORT = ["--fast", "--quiet", "--period", "4", "--size-x", "0.5", "--size-y", "0.25"]


def console_script(name):
    """The installed console script ``name`` of this environment (next to the interpreter)."""
    found = shutil.which(name, path=sysconfig.get_path("scripts")) or shutil.which(
        name, path=str(Path(sys.executable).parent))
    assert found, f"console script {name} is not installed"
    return found


def offboard(*argv, env=None, timeout=120):
    return subprocess.run([console_script("offboard"), "fly", *argv], capture_output=True, text=True,
                          timeout=timeout, env=env)


def _model_file(path, *, mu=None):
    v = px4(dt=0.01)
    m, w = v.model, v.weights
    data = {"F0": m.F0, "G0": m.G0, "F": m.F, "G": m.G, "Q": w.Q, "R": w.R}
    doc = {**{k: a.tolist() for k, a in data.items()}, "dt": 0.01, "name": "mydrone"}
    if mu is not None:
        doc["mu"] = mu
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.slow
def test_a_flight_shows_its_gain_its_picture_and_the_model_default(tmp_path):
    """Items 2, 3, 5, 10 in one short lockstep flight of a model file without mu.

    Its design (mu 1e10) has no position feedback and a gain margin below 2 (issue 16): refused before
    arming, and flown with a lower requirement, with the warning that says why.
    """
    model = _model_file(tmp_path / "mydrone.json")
    png = tmp_path / "flight.png"
    refused = offboard("--model", str(model), *SHORT)
    assert refused.returncode == 2 and refused.stdout == "" and len(refused.stderr.strip().splitlines()) == 1
    assert "may not fly: gain margin" in refused.stderr and "below 2" in refused.stderr
    p = offboard("--model", str(model), "--json", "--plot", str(png), "--gain-margin", "1.4", *SHORT)
    assert p.returncode == 0, p.stderr
    assert "has no 'mu'" in p.stderr and f"mu = {DEFAULT_MU:g}" in p.stderr  # item 2: the same rule, printed
    weak = [line for line in p.stderr.splitlines() if line.startswith("offboard: warning: position feedback")]
    assert len(weak) == 4 and all(f"mu = {DEFAULT_MU:g} is large against Q" in line for line in weak)
    out = json.loads(p.stdout)
    v = px4(dt=0.01)
    expected = design(v.model, v.weights, form="closed", mu=DEFAULT_MU, method="doubling").K
    np.testing.assert_allclose(out["K"], expected, rtol=1e-9, atol=1e-12)  # item 5: the gain flown
    assert out["margins"]["requirements"]["gain_margin"] == 1.4 and out["margins"]["passed"]
    assert out["K_states"] == list(STATE_LABELS)
    assert out["plot"] == f"written to {png.resolve()}"  # item 3: where the picture went
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_plot_to_an_unwritable_path_fails_before_the_flight(tmp_path):
    (tmp_path / "d.png").mkdir()
    for target, needle in ((tmp_path / "missing-dir" / "f.png", "does not exist"),
                           (tmp_path / "d.png", "not a writable file"), (tmp_path / "f.txt", "PNG")):
        p = offboard("--plot", str(target), *SHORT)
        assert p.returncode == 2, p.stderr
        assert p.stdout == "" and len(p.stderr.strip().splitlines()) == 1
        assert "--plot" in p.stderr and needle in p.stderr


def test_plot_without_matplotlib_exits_4_with_an_install_hint(tmp_path):
    shadow = tmp_path / "shadow" / "matplotlib"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ModuleNotFoundError(\"No module named 'matplotlib'\", "
                                        "name='matplotlib')\n")
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(shadow.parent)}
    p = offboard("--plot", str(tmp_path / "f.png"), *SHORT, env=env)
    assert p.returncode == 4, p.stderr
    assert p.stdout == "" and len(p.stderr.strip().splitlines()) == 1
    assert "pip install" in p.stderr and "plot" in p.stderr


def test_no_vehicle_prints_no_summary_of_nothing():
    with socket_port() as port:
        p = offboard("--url", f"udpout://127.0.0.1:{port}", "--quiet", "--connect-timeout", "1")
    assert p.returncode == 4
    # nothing happened: after the pre-flight summary, no flight summary of nothing
    assert "flight NOT completed" not in p.stdout and "nan" not in p.stdout and "RMS" not in p.stdout
    assert p.stdout.startswith("pre-flight summary (nothing sent yet):")
    errors = [line for line in p.stderr.splitlines()
              if line.startswith("offboard:") and not line.startswith("offboard: warning:")]
    assert len(errors) == 1 and "no link" in errors[0]


class socket_port:
    """A UDP port on loopback that nobody answers on (bound, then released)."""

    def __enter__(self):
        import socket

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        return self.sock.getsockname()[1]

    def __exit__(self, *exc):
        self.sock.close()


async def test_a_refused_flight_summarizes_what_happened_only():
    cfg = MockConfig(url="udpin://127.0.0.1:0", speed="realtime", preflight_failure="gyro not calibrated")
    async with MockVehicle(cfg) as mock:
        import asyncio

        proc = await asyncio.create_subprocess_exec(
            console_script("offboard"), "fly", "--url", f"udpout://127.0.0.1:{mock.address[1]}", "--quiet",
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
        out, err = await asyncio.wait_for(proc.communicate(), 60)
    out, err = out.decode(), err.decode()
    assert proc.returncode == 3, err
    first = next(line for line in out.splitlines() if line.startswith("flight "))
    assert first.startswith("flight NOT completed: ") and len(first) > len("flight NOT completed: ")
    assert "nan" not in out and "RMS" not in out  # no tracking happened: no tracking figures
    assert "no tracking" in out and "vehicle at the end" in out
    assert "gain K (u = u_ff + K x" in out  # item 5: the gain is visible in the text summary too
    gain_rows = [line for line in out.splitlines() if line.strip().startswith(("north m/s:", "east m/s:",
                                                                               "down m/s:", "yaw rad/s:"))]
    assert len(gain_rows) == 4 and all(len(r.split(":")[1].split()) == 8 for r in gain_rows)


def test_a_gain_for_another_rho_is_refused_with_what_differs(tmp_path):
    """Items 6 and 7: the message says rho differs, not 'another model ... not for the same model'."""
    model = _model_file(tmp_path / "mydrone.json", mu=1.0)
    gain = tmp_path / "g.json"
    d = subprocess.run([console_script("rrlqr"), "design", "--model", str(model), "--rho", "1.3",
                        "--method", "doubling", "--format", "json", "--output", str(gain)],
                       capture_output=True, text=True)
    assert d.returncode == 0, d.stderr
    p = offboard("--model", str(model), "--gain", str(gain), *SHORT)
    assert p.returncode == 2 and p.stdout == ""
    assert "rho = 1.3" in p.stderr and "different matrices" not in p.stderr and "mydrone" in p.stderr


def test_the_flight_picture_has_what_engineers_look_for(tmp_path):
    """Item 10, on a synthetic log built from LOG_COLUMNS: path, altitude, per-axis errors and velocities."""
    pytest.importorskip("matplotlib")
    from offboard.flight._report import _phase_spans, flight_figure

    phases = ["takeoff"] * 50 + ["offboard"] * 5 + ["track"] * 100 + ["hold"] * 20 + ["land"] * 30
    n = len(phases)
    t = np.arange(n) * 0.01
    rows = []
    for k in range(n):
        row = dict.fromkeys(LOG_COLUMNS, 0.0)
        row.update(phase=phases[k], event="", mode="OFFBOARD", landed_state="IN_AIR", time_s=t[k],
                   vehicle_time_s=100.0 + t[k], t_ref_s=t[k])
        row["meas_north_m"], row["ref_north_m"] = np.sin(t[k]), np.sin(t[k]) + 0.01
        row["meas_down_m"] = row["ref_down_m"] = -2.0
        rows.append(row)
    log = tmp_path / "log.csv"
    log.write_text(",".join(LOG_COLUMNS) + "\n" + "\n".join(",".join(str(r[c]) for c in LOG_COLUMNS)
                                                             for r in rows) + "\n")
    fig = flight_figure(log, title="synthetic")
    titles = " | ".join(ax.get_title() for ax in fig.axes)
    for needed in ("from above", "altitude", "position error per axis", "velocity north", "velocity east",
                   "velocity down"):
        assert needed in titles
    for ax in fig.axes:
        if ax.lines:  # every drawn axis names its quantity with a unit
            assert "(" in ax.get_ylabel() and ")" in ax.get_ylabel(), ax.get_title()
    path_ax = next(ax for ax in fig.axes if "from above" in ax.get_title())
    assert path_ax.get_xlabel() == "east (m)" and path_ax.get_ylabel() == "north (m)"
    legend_texts = {t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()}
    assert {"takeoff", "offboard", "track", "hold", "land"} <= legend_texts
    spans = _phase_spans(t, np.array(phases))
    assert [s[0] for s in spans] == ["takeoff", "offboard", "track", "hold", "land"]
    assert spans[0][1] == 0.0 and spans[-1][2] == t[-1]
    assert all(a[2] == b[1] for a, b in itertools.pairwise(spans))  # contiguous, no gaps
    import matplotlib.pyplot as plt

    plt.close(fig)
