"""What the summaries say: which axes the gain flies and which are held (and by what law), the maximum
position error after the entry transient with the entry's own apart (summary, JSON, campaign statistics and
picture alike), and ``offboard excite`` over a URL with its pre-flight summary and the log it wrote."""

import asyncio
import json
import math
import sys

import numpy as np
import pytest

from offboard.campaign._flights import _metrics
from offboard.flight._flight import ENTRY_FRACTION, ENTRY_MAX_S, split_entry
from offboard.flight._report import flight_figure, read_log
from rrlqr.identify import AxisStructure, realize
from rrlqr.vehicles import AXES, POSITION_OF
from sitl_mock import MockConfig, MockVehicle

DT = 0.01
LOW = ["--altitude", "1", "--min-altitude", "0.3"]  # a shorter landing
SHORT = ["--quiet", "--period", "4", "--size-x", "0.5", "--size-y", "0.25", *LOW]


async def run(*argv, timeout_s=120):
    pipe = asyncio.subprocess.PIPE
    proc = await asyncio.create_subprocess_exec(sys.executable, "-m", "offboard", *argv, stdout=pipe,
                                                stderr=pipe)
    out, err = await asyncio.wait_for(proc.communicate(), timeout_s)
    return proc.returncode, out.decode(), err.decode()


def vertical_model(path):
    """A model of the vertical axis only (first order, four vertices): the other axes are not in it."""
    def first(tau, k):
        a = math.exp(-DT / tau)
        return [a, k * (1 - a)]

    model, layout, w = realize([AxisStructure("vd", 1, 0)], np.asarray(first(0.4, 0.9)),
                               np.asarray([first(t, k) for t in (0.3, 0.5) for k in (0.8, 1.0)]), dt=DT,
                               name="vertical")
    path.write_text(json.dumps({"name": "vertical", "dt": DT, "states": list(layout.states),
                                "inputs": list(layout.inputs), "F0": model.F0.tolist(),
                                "G0": model.G0.tolist(), "F": model.F.tolist(), "G": model.G.tolist(),
                                "Q": w.Q.tolist(), "R": w.R.tolist(), "mu": 1.0}))
    return [POSITION_OF[name.removeprefix("sp_")] for name in layout.inputs]


def control_lines(text):
    return [line.strip() for line in text.splitlines() if line.strip().startswith("control: ")]


async def test_the_summaries_name_the_axes_the_gain_flies_and_those_held_by_position_hold(tmp_path):
    model, log = tmp_path / "vertical.json", tmp_path / "f.csv"
    flown = vertical_model(model)
    held = [POSITION_OF[a] for a in AXES if POSITION_OF[a] not in flown]
    assert flown == ["down"] and held == ["north", "east", "yaw"]
    async with MockVehicle(MockConfig(url="udpin://127.0.0.1:0", model=str(model), rate_hz=100.0,
                                      speed="fast")) as mock:
        code, out, err = await run("fly", "--url", f"udpout://127.0.0.1:{mock.address[1]}", "--model",
                                   str(model), "--log", str(log), *SHORT)
    assert code == 0, err
    pre, end = out.split("flight completed")
    assert pre.startswith("pre-flight summary (nothing sent yet):")
    (before,), (after,) = control_lines(pre), control_lines(end)
    assert before == after
    assert after.startswith(f"control: gain K on {', '.join(flown)} (u = u_ff + K x); "
                            f"{', '.join(held)} not in the model: held on the reference by position hold, "
                            "not by the gain: v_ref + k (p_ref - p), k = 1 1/s")
    # the law said is the law flown: on every tracking period, the held axes' setpoints are v_ref + k e_p
    d = read_log(log)
    rows = (d["phase"] == "track") & np.isfinite(d["sp_vn_m_s"])
    for axis, vel in (("north", "vn"), ("east", "ve")):
        expected = d[f"ref_{vel}_m_s"] + 1.0 * (d[f"ref_{axis}_m"] - d[f"meas_{axis}_m"])
        np.testing.assert_allclose(d[f"sp_{vel}_m_s"][rows], expected[rows], atol=2e-5)
    # the text summary's error lines: the max after the entry, the entry apart
    line = next(x for x in end.splitlines() if x.startswith("  position error:"))
    assert line.endswith(" m after the entry transient") and ", max " in line
    assert any(x.startswith("  entry transient: max ") for x in end.splitlines())


def independent_split(t, e):
    """The entry rule, written out: the first sample at or below 5 % of the first, or 2 s in; none at all
    when the error grows above the first sample's before that."""
    for k in range(len(e)):
        if e[k] > e[0]:
            return 0
        if e[k] <= 0.05 * e[0] or t[k] - t[0] >= 2.0:
            return k
    return len(e)


def test_the_split_follows_the_stated_rule():
    assert (ENTRY_FRACTION, ENTRY_MAX_S) == (0.05, 2.0)  # the rule independent_split writes out
    t = np.arange(0.0, 6.0, DT)
    decaying = 0.1 * np.exp(-t / 0.15) + 0.004 * np.abs(np.sin(3.0 * t))
    never = 0.1 + 0.0 * t  # never settles: 2 s of entry
    perfect = np.r_[0.0, 0.003 * np.ones(len(t) - 1)]  # a zero start: no entry at all
    diverging = 0.09 * np.exp(t / 0.3)  # an unstable gain: the error grows from the start
    for e in (decaying, never, perfect, diverging):
        s, k = split_entry(t, e), independent_split(t, e)
        assert s.index == k
        assert s.entry_max_m == e[:max(k, 1)].max() and s.after_max_m == e[k:].max()
        assert s.entry_s == pytest.approx(t[k] - t[0])
    assert split_entry(t, diverging).after_max_m == diverging.max()  # its largest error is never set apart
    short = split_entry(t[:50], never[:50])  # tracking ended within the entry
    assert short.index == 50 and math.isnan(short.after_max_m) and short.entry_max_m == 0.1
    assert math.isnan(split_entry([], []).entry_max_m)


async def test_the_max_error_is_the_one_after_the_entry_in_summary_json_campaign_and_picture(tmp_path):
    log = tmp_path / "f.csv"
    code, out, err = await run("fly", "--fast", "--json", "--log", str(log), *SHORT)
    assert code == 0, err
    s = json.loads(out)
    everything = [POSITION_OF[a] for a in AXES]  # the built-in model flies every axis by its gain
    assert s["control"] == {"gain_axes": everything, "held_axes": [], "hold_gain_1_s": None,
                            "text": f"gain K on {', '.join(everything)} (u = u_ff + K x); no axis held"}
    d = read_log(log)
    rows = (d["phase"] == "track") & np.isfinite(d["position_error_m"])
    t, e = d["t_ref_s"][rows], d["position_error_m"][rows]
    k = independent_split(t, e)
    print(f"\nfigure-8, px4: error at the start of tracking {e[0]:.4f} m (the largest: {e.argmax() == 0}), "
          f"entry {t[k]:.2f} s; max after it {e[k:].max():.4f} m; summary max "
          f"{s['max_position_error_m']:.4f} m, entry {s['entry_position_error_m']:.4f} m")
    assert e.argmax() == 0 and e[0] > 5 * e[k:].max()  # the hand-over is this flight's largest error
    assert s["max_position_error_m"] == pytest.approx(e[k:].max(), rel=1e-5)
    assert s["entry_position_error_m"] == pytest.approx(e[0], rel=1e-5)
    assert s["entry_transient_s"] == pytest.approx(t[k] - t[0], abs=1e-6)
    m = _metrics(log)  # the campaign's statistics of this log
    assert m["max_position_m"] == pytest.approx(e[k:].max(), rel=1e-4)
    assert m["entry_position_m"] == pytest.approx(e[0], rel=1e-4)
    fig = flight_figure(log)
    titles = [ax.get_title() for ax in fig.axes]
    assert any(f"max |e| {e[k:].max():.4f} m after the entry transient; {e[0]:.4f} m in it" in title
               for title in titles), titles
    import matplotlib.pyplot as plt

    plt.close(fig)


async def test_excite_over_a_url_shows_its_preflight_its_axes_and_the_log_it_wrote(tmp_path):
    log = tmp_path / "excite.csv"
    async with MockVehicle(MockConfig(url="udpin://127.0.0.1:0", rate_hz=100.0, speed="fast")) as mock:
        code, out, err = await run("excite", "--url", f"udpout://127.0.0.1:{mock.address[1]}", "--quiet",
                                   "--axes", "down", "--duration", "2", "--log", str(log), *LOW)
    assert code == 0, err
    assert out.startswith("pre-flight summary (nothing sent yet):")
    pre, end = out.split("flight completed")
    (before,), (after,) = control_lines(pre), control_lines(end)
    assert before == after and after.startswith("control: excitation on down, one axis at a time")
    assert "and north, east, yaw throughout, held by position hold" in after
    rows = len(log.read_text().splitlines()) - 1  # the header aside
    assert f"  log: written to {log.resolve()} ({rows} rows)" in end.splitlines()
