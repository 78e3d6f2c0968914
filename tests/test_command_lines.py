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
    text = _help_text(script, tuple(words))
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if re.match(rf"\s+(-\w, )?{re.escape(option)}\b", line))
    entry = [lines[start]]
    for line in lines[start + 1:]:
        if re.match(r"\s{2,}-", line) or not line.startswith(" " * 10):
            break
        entry.append(line)
    return " ".join(" ".join(entry).split())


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
    ("sitl-mock", ["--failsafe", "explode"], "invalid choice"),
    ("sitl-mock", ["--alpha", "bogus"], "--alpha must be"),
])
def test_mistakes_get_one_line_that_names_the_option(script, argv, needle):
    p = run(script, *argv)
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert needle in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    for field in ("rate_hz", "horizontal_speed_m_s", "vertical_speed_m_s", "yaw_rate_rad_s", "allow_remote",
                  "process_noise_std"):
        assert field not in p.stderr
    assert "Traceback" not in p.stderr


def test_a_negative_number_is_a_value_not_an_option():
    p = run("rrlqr", "design", "--example", "paper1", "--mu", "-1.5")
    assert p.returncode == 2 and "--mu must be a finite number > 0" in p.stderr
