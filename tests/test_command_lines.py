"""The three console scripts as a newcomer meets them: help with defaults and units, typos, errors."""

import argparse
import functools
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest


def console_script(name):
    """The installed console script ``name`` of this environment (next to the interpreter)."""
    found = shutil.which(name, path=sysconfig.get_path("scripts")) or shutil.which(
        name, path=str(Path(sys.executable).parent))
    assert found, f"console script {name} is not installed"
    return found


def run(name, *argv, timeout=60):
    return subprocess.run([console_script(name), *argv], capture_output=True, text=True, timeout=timeout)


def _parsers():
    from offboard.cli import build_parser as offboard_parser
    from rrlqr.cli import build_parser as rrlqr_parser
    from sitl_mock.cli import _parser as sitl_parser

    def walk(p, words):
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for name, sp in a.choices.items():
                    yield from walk(sp, [*words, name])
            elif a.option_strings and a.dest != "help":
                yield words, a

    roots = (("rrlqr", rrlqr_parser()), ("offboard", offboard_parser()), ("sitl-mock", sitl_parser()))
    for script, root in roots:
        yield from ((script, words, action) for words, action in walk(root, []))


OPTIONS = list(_parsers())
#: A unit, or the word that says the number has none.
UNIT = re.compile(r"(\b(s|Hz|m|m/s|rad|rad/s|dimensionless|relative)\b|integer|number of|steps|points|seed|"
                  r"std|state units|each state's unit|\(m/s\))")


@functools.cache
def _help_text(script, words):
    p = run(script, *words, "--help")
    assert p.returncode == 0
    return p.stdout


def _help_of(script, words, option):
    """The rendered help entry of ``option`` as ``script words --help`` prints it (one string)."""
    return _entry(_help_text(script, tuple(words)), option)


@pytest.mark.parametrize(("script", "words"), [("rrlqr", ["design"]), ("rrlqr", ["margin"]),
                                               ("offboard", ["fly"]), ("sitl-mock", [])])
def test_help_shows_every_default_and_unit(script, words):
    """Item 8: every option has help; a default (other than 'off') is shown; numbers carry a unit."""
    for s, w, action in OPTIONS:
        if s != script or w != words:
            continue
        option = action.option_strings[-1]
        entry = _help_of(script, words, option)
        assert action.help, f"{script} {' '.join(words)} {option} has no help"
        has_default = action.default not in (None, False, []) and action.nargs != 0  # flags are off
        if has_default:
            assert "default" in entry, f"{option}: no default in {entry!r}"
        if action.type in (float, int) and action.nargs != 0:
            assert UNIT.search(entry), f"{option}: no unit in {entry!r}"
        if action.choices is not None:
            assert all(str(c) in entry for c in action.choices), f"{option}: choices not listed in {entry!r}"


@pytest.mark.parametrize(("script", "argv", "needle"), [
    ("offboard", ["fly", "--lap", "2"], "unrecognized option --lap (did you mean --laps?)"),
    ("rrlqr", ["design", "--exmaple", "paper1"], "unrecognized option --exmaple (did you mean --example?)"),
    ("rrlqr", ["design", "--example", "paper1", "--for", "block"], "did you mean --form?"),
    ("sitl-mock", ["--rat", "10"], "did you mean --rate?"),
    ("offboard", ["fly", "--model", "quadrotr"], "did you mean 'quadrotor'?"),
    ("sitl-mock", ["--model", "quadrotr"], "did you mean 'quadrotor'?"),
    ("rrlqr", ["design", "--example", "paper"], "did you mean 'paper1'?"),
    ("offboard", ["fly", "--max-speed", "-1"], "--max-speed must be"),
    ("offboard", ["fly", "--max-vertical-speed", "0"], "--max-vertical-speed must be"),
    ("offboard", ["fly", "--max-yaw-rate", "nan"], "--max-yaw-rate must be"),
    ("offboard", ["fly", "--seed", "-1"], "--seed must be"),
    ("sitl-mock", ["--rate", "0"], "--rate must be"),
    ("sitl-mock", ["--rate", "300"], "--rate must be at most 250"),
    ("sitl-mock", ["--url", "udpout://8.8.8.8:14540"], "pass --allow-remote"),
    ("sitl-mock", ["--process-noise", "-1"], "--process-noise must be"),
    ("sitl-mock", ["--failsafe", "explode"],
     "argument --failsafe: unknown value 'explode' (choose one of hold, land)"),
    ("sitl-mock", ["--alpha", "bogus"], "--alpha must be"),
    # an abbreviation points to the option it abbreviates, a misspelt value to the choice it misspells
    ("offboard", ["fly", "--alt", "3"], "unrecognized option --alt (did you mean --altitude?)"),
    ("offboard", ["excite", "--alt", "3"], "unrecognized option --alt (did you mean --altitude?)"),
    ("offboard", ["fly", "--plant", "multirotr"], "argument --plant: unknown value 'multirotr': did you mean "
                                                  "'multirotor'?"),
    ("offboard", ["fly", "--airframe", "crazyfly"], "unknown airframe 'crazyfly': did you mean 'crazyflie'?"),
    ("sitl-mock", ["--plant", "multirotor", "--airframe", "crazyfly"], "did you mean 'crazyflie'?"),
    ("sitl-mock", ["--autopilot", "pd"], "argument --autopilot: unknown value 'pd': did you mean 'pid'?"),
    ("offboard", ["fly", "--transport", "mavsd"], "argument --transport: unknown value 'mavsd': did you mean "
                                                  "'mavsdk'?"),
    ("offboard", ["excite", "--signal", "chrip"], "did you mean 'chirp'?"),
    ("offboard", ["identify", "a.csv", "--format", "jsno"], "did you mean 'json'?"),
    ("offboard", ["flyy"], "argument COMMAND: unknown command 'flyy': did you mean 'fly'?"),
    ("rrlqr", ["desgn"], "unknown command 'desgn': did you mean 'design'?"),
    ("rrlqr", ["design", "--example", "px4", "--method", "doubing"], "did you mean 'doubling'?"),
    # --fast says the vehicle steps in lockstep, at --url too: MAVSDK is refused before anything is opened
    ("offboard", ["fly", "--fast", "--url", "udpout://127.0.0.1:9", "--transport", "mavsdk"],
     "cannot fly a lockstep vehicle (--fast)"),
    ("offboard", ["excite", "--fast", "--url", "udpout://127.0.0.1:9", "--transport", "mavsdk"],
     "cannot fly a lockstep vehicle (--fast)"),
])
def test_mistakes_get_one_line_that_names_the_option(script, argv, needle):
    p = run(script, *argv)
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert needle in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    # one prefix for every error of a command, found by argparse or by the command (no "offboard fly:")
    assert p.stderr.startswith(f"{script}: error: "), p.stderr
    for field in ("rate_hz", "horizontal_speed_m_s", "vertical_speed_m_s", "yaw_rate_rad_s", "allow_remote",
                  "process_noise_std"):
        assert field not in p.stderr
    assert "Traceback" not in p.stderr


def _mentions(entry, value):
    """Whether a help ``entry`` gives the default ``value``: a number after the word "default" equal to it
    (1e6, 1000000, 1e+06 alike), or its text (a list joined by commas) anywhere in the entry."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        tail = entry[entry.index("default"):]
        numbers = re.findall(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?", tail, flags=re.IGNORECASE)
        return any(float(x) == float(value) for x in numbers)
    forms = [",".join(map(str, value)), *map(str, value)] if isinstance(value, list | tuple) else [str(value)]
    packed = "".join(entry.split())  # the wrapping may break a value at a hyphen
    return any("".join(form.split()) in packed for form in forms)


HELP_PARSERS = sorted({(script, tuple(words)) for script, words, _ in OPTIONS})


@pytest.mark.parametrize(("script", "words"), HELP_PARSERS)
def test_every_option_of_every_command_shows_its_default(script, words):
    """Every option with a default (not None, not suppressed) says it in --help, and says what it is; flags
    (store_true, -v counts: off unless given) and an empty list (a repeatable option given no times) are
    exempt. The help is argparse's own rendering of the parser each console script builds."""
    from offboard.cli import build_parser as offboard_parser
    from rrlqr.cli import build_parser as rrlqr_parser
    from sitl_mock.cli import _parser as sitl_parser

    parser = {"rrlqr": rrlqr_parser, "offboard": offboard_parser, "sitl-mock": sitl_parser}[script]()
    for word in words:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[word]
    text = parser.format_help()
    checked = 0
    for s, w, action in OPTIONS:
        if s != script or tuple(w) != words:
            continue
        if action.nargs == 0 or action.default in (None, argparse.SUPPRESS, []):
            continue
        where = f"{script} {' '.join(words)} {action.option_strings[-1]}"
        entry = _entry(text, action.option_strings[0])
        assert "default" in entry, f"{where}: no default in {entry!r}"
        assert _mentions(entry, action.default), f"{where}: default {action.default!r} not in {entry!r}"
        checked += 1
    assert checked > 0 or words == ()


def test_every_url_option_names_every_link_form():
    """serial_flowcontrol:// (RTS/CTS) is a form the link layer takes: every --url help says so."""
    seen = 0
    for script, words, action in OPTIONS:
        if action.dest == "url":
            seen += 1
            for form in ("udpin://", "udpout://", "tcpin://", "tcpout://", "serial://", "serial_flowcontrol://"):
                assert form in action.help, (script, words, form)
    assert seen == 3  # offboard fly, offboard excite, sitl-mock


def _entry(text, option):
    """The help entry of ``option`` in a rendered help ``text``, as one string."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if re.match(rf"\s+(-\w, )?{re.escape(option)}\b", line))
    entry = [lines[start]]
    for line in lines[start + 1:]:
        if re.match(r"\s{2,}-", line) or not line.startswith(" " * 10):
            break
        entry.append(line)
    return " ".join(" ".join(entry).split())


def test_a_negative_number_is_a_value_not_an_option():
    p = run("rrlqr", "design", "--example", "paper1", "--mu", "-1.5")
    assert p.returncode == 2 and "--mu must be a finite number > 0" in p.stderr
