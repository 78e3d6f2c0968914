"""The figure-8 with the built-in ``px4`` gains on the multirotor plant, a vehicle the design never saw."""

import asyncio
import json
import sys

import pytest

from offboard.cli import main

pytest.importorskip("rotorpy", reason="the multirotor plant needs the 'sim' extra")


async def run_cli(*argv):
    pipe = asyncio.subprocess.PIPE
    proc = await asyncio.create_subprocess_exec(sys.executable, "-m", "offboard", *argv, stdout=pipe,
                                                stderr=pipe)
    out, err = await asyncio.wait_for(proc.communicate(), 120)
    return proc.returncode, out.decode(), err.decode()


@pytest.mark.slow
@pytest.mark.parametrize(("wind", "autopilot"), [("none", "px4"), ("dryden:3", "px4"), ("none", "pid")])
async def test_the_8_on_the_multirotor_with_the_px4_gains_flies_and_lands(wind, autopilot):
    code, out, err = await run_cli("fly", "--fast", "--json", "--quiet", "--plant", "multirotor",
                                   "--wind", wind, "--autopilot", autopilot, "--seed", "3")
    assert code == 0, err
    s = json.loads(out)
    # No threshold on the error: how well gains designed for the first-order polytope fly a rigid body
    # behind PX4's cascade, or behind the pid style's kicking loops, is the finding, printed here.
    print(f"multirotor px4-sih, {autopilot} autopilot, wind {wind}: RMS {s['rms_position_error_m']:.4f} m, "
          f"max {s['max_position_error_m']:.4f} m over {s['tracking_s']:.1f} s")
    assert s["completed"] and s["final_landed_state"] == "ON_GROUND" and not s["armed_at_end"]
    assert s["rms_position_error_m"] > 0.0


@pytest.mark.parametrize(("argv", "needle"), [
    (["--plant", "multirotor", "--wind", "gale"], "wind"),
    (["--plant", "multirotor", "--mass-scale", "0"], "mass-scale"),
    (["--plant", "multirotor", "--airframe", "zeppelin"], "airframe"),
    (["--wind", "dryden:3"], "multirotor"),
    (["--autopilot", "pid"], "multirotor"),
])
def test_bad_plant_options_are_one_line_and_exit_code_2(argv, needle, capsys):
    assert main(["fly", "--fast", "--quiet", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err


@pytest.mark.parametrize("command", ["fly", "excite"])
def test_a_mistyped_autopilot_gets_a_suggestion_and_exit_code_2(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--fast", "--quiet", "--plant", "multirotor", "--autopilot", "pdi"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and "did you mean 'pid'?" in err, err
    with pytest.raises(SystemExit):
        main([command, "--help"])
    assert "(default: px4)" in " ".join(capsys.readouterr().out.split())


def test_a_missing_sim_extra_is_one_line_with_a_hint_and_exit_code_4(monkeypatch, capsys):
    for name in [m for m in sys.modules if m == "rotorpy" or m.startswith("rotorpy.")] + ["rotorpy"]:
        monkeypatch.setitem(sys.modules, name, None)  # as if it were not installed
    monkeypatch.delitem(sys.modules, "sitl_mock._multirotor", raising=False)
    assert main(["fly", "--fast", "--quiet", "--plant", "multirotor"]) == 4
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'rrlqr[sim]'" in err, err
