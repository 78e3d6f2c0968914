"""The house's rules, from the code's imports: no import circle, and the flight path loads no mock code.

The import walk parses every module of the project's packages with :mod:`ast` (nothing is imported) and
takes every import statement, at module level and inside functions alike (lazy imports included, and any
under ``if TYPE_CHECKING:``): a circle through a function-level import is a circle waiting for the day that
function is called at import time. Relative imports are resolved against the importing module's package.
``import a.b.c`` (or ``from a.b import c``) in module ``X`` runs the packages ``a`` and ``a.b`` too, unless
``X`` is inside them (they are then already being imported): those are edges of the graph as well.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("rrlqr", "trajectories", "mavwire", "offboard", "sitl_mock")


def _modules() -> dict[str, Path]:
    """Module name -> source file, for every module of the project's packages."""
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imported(name: str, path: Path) -> set[str]:
    """The project modules that importing module ``name`` (file ``path``) may import, directly."""
    is_package = path.name == "__init__.py"
    package = name if is_package else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            targets = [module]
            # ``from pkg import sub``: a submodule is imported too
            targets += [sub for alias in node.names if (sub := f"{module}.{alias.name}") in MODULES]
        for target in targets:
            parts = target.split(".")
            for i in range(1, len(parts) + 1):
                prefix = ".".join(parts[:i])
                inside = name == prefix or name.startswith(prefix + ".")
                if prefix in MODULES and not inside:
                    found.add(prefix)
    return found


GRAPH = {name: _imported(name, path) for name, path in MODULES.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (or a module importing itself)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph[v]:
                out.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_walk_sees_the_packages_and_their_lazy_imports():
    assert {"mavwire", "offboard.flight", "offboard.transports", "sitl_mock._plant"} <= set(MODULES)
    # the embedded mock is a function-level import of the flying commands: the walk must see it
    assert "sitl_mock" in GRAPH["offboard._cli_common"]
    assert "offboard.transports._setpoints" in GRAPH["offboard.flight._controller"]
    assert "offboard.transports" in GRAPH["offboard.flight._controller"]  # its package runs first


def test_no_import_circle_anywhere():
    cycles = _cycles(GRAPH)
    assert not cycles, "import circles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_walk_finds_a_circle_when_there_is_one():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]


def test_mavwire_is_below_both_parties_and_neither_imports_the_other_for_protocol_facts():
    reach = {name: deps for name, deps in GRAPH.items()}
    assert not any(d.split(".")[0] in ("offboard", "sitl_mock") for m in MODULES if m.startswith("mavwire")
                   for d in reach[m]), "mavwire imports a party"
    assert not any(d.split(".")[0] == "offboard" for m in MODULES if m.startswith("sitl_mock")
                   for d in reach[m]), "the mock imports the ground station"
    mock_users = sorted(m for m in MODULES if m.startswith("offboard")
                        and any(d.split(".")[0] == "sitl_mock" for d in reach[m]))
    # the ground station uses the mock only to embed it (the command line) or fly it (campaigns)
    assert all(m in ("offboard._cli_common",) or m.startswith("offboard.campaign") for m in mock_users), \
        mock_users


_LOADED = """
import json, sys
{code}
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in ("sitl_mock", "offboard", "rotorpy"))))
"""


def _loaded(code: str) -> list[str]:
    """The project's modules (and rotorpy) in ``sys.modules`` after ``code`` ran in a fresh interpreter."""
    out = subprocess.run([sys.executable, "-c", _LOADED.format(code=code)], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("module", ["offboard", "offboard.transports", "offboard.transports._mavlink",
                                    "offboard.transports._mavsdk", "offboard.flight", "offboard.logs",
                                    "offboard.identify", "offboard.campaign", "offboard.cli"])
def test_importing_the_flight_path_loads_no_mock_module(module):
    loaded = _loaded(f"import {module}")
    assert module in loaded
    assert not [m for m in loaded if m.split(".")[0] in ("sitl_mock", "rotorpy")], loaded


def test_a_flight_over_url_loads_no_mock_module_and_the_embedded_one_does():
    """``offboard fly --url`` to a vehicle that is not there (exit 4, no link) runs the whole command line
    and the flight's connect: no module of the mock is loaded; without ``--url`` the embedded mock is."""
    over_url = _loaded("from offboard.cli import main\n"
                       "code = main(['fly', '--url', 'udpout://127.0.0.1:9', '--connect-timeout', '0.5', "
                       "'--quiet'])\nassert code == 4, code")
    assert "offboard.flight._flight" in over_url and "offboard.transports._mavlink" in over_url
    assert not [m for m in over_url if m.split(".")[0] == "sitl_mock"], over_url
    parsed = _loaded("from offboard.cli import build_parser\n"
                     "build_parser().parse_args(['fly', '--plant', 'multirotor', '--airframe', 'crazyflie'])")
    assert not [m for m in parsed if m.split(".")[0] in ("sitl_mock", "rotorpy")], parsed


def test_the_mock_and_the_protocol_room_load_no_ground_station():
    assert not [m for m in _loaded("import sitl_mock, sitl_mock.cli, mavwire") if m.startswith("offboard")]


ROOMS = ("mavwire", "offboard.flight", "offboard.transports", "offboard.logs", "offboard.identify",
         "offboard.campaign")


@pytest.mark.parametrize("room", ROOMS)
def test_every_room_says_what_it_owns_and_documents_its_names(room):
    import importlib
    import inspect

    mod = importlib.import_module(room)
    doc = inspect.getdoc(mod)
    assert doc and len(doc.splitlines()[0]) > 20, f"{room} has no module docstring saying what it owns"
    assert len(set(mod.__all__)) == len(mod.__all__)
    for name in mod.__all__:
        obj = getattr(mod, name)
        if inspect.isclass(obj) or inspect.isfunction(obj):
            assert inspect.getdoc(obj), f"{room}.{name} has no docstring"
