"""The curated public surface of every room: what __all__ lists exists, is documented, and suffices."""

import ast
import importlib
import inspect
import re
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("rrlqr", "trajectories", "offboard", "sitl_mock")
PUBLIC_MODULES = (*ROOMS, "rrlqr.baselines", "rrlqr.montecarlo", "rrlqr.tuning", "rrlqr.validation",
                  "rrlqr.vehicles",
                  "rrlqr.examples", "rrlqr.cli", "offboard.cli", "sitl_mock.cli")


@pytest.mark.parametrize("module", PUBLIC_MODULES)
def test_every_public_name_exists_and_is_documented(module):
    mod = importlib.import_module(module)
    assert inspect.getdoc(mod), f"{module} has no module docstring"
    assert len(set(mod.__all__)) == len(mod.__all__)
    for name in mod.__all__:
        obj = getattr(mod, name)
        if inspect.isclass(obj) or inspect.isfunction(obj) or inspect.ismodule(obj):
            assert inspect.getdoc(obj), f"{module}.{name} has no docstring"
        if inspect.isclass(obj):
            for attr, member in vars(obj).items():
                if attr.startswith("_") or not (inspect.isfunction(member) or isinstance(member, property)):
                    continue
                assert inspect.getdoc(getattr(obj, attr)), f"{module}.{name}.{attr} has no docstring"


def test_the_transports_implement_the_documented_protocol():
    from offboard import MavsdkTransport, PymavlinkTransport, Transport

    protocol = {n for n in vars(Transport) if not n.startswith("_")} - {"name"}
    for cls in (PymavlinkTransport, MavsdkTransport):
        assert Transport in cls.__mro__
        for name in protocol:
            assert inspect.getdoc(getattr(cls, name)), f"{cls.__name__}.{name} has no docstring"


def test_internal_helpers_are_not_on_the_top_level_surface():
    import rrlqr
    import rrlqr.validation

    assert "as_positive_scalar" not in rrlqr.__all__
    assert "as_positive_scalar" in rrlqr.validation.__all__
    with pytest.warns(DeprecationWarning, match="rrlqr.validation"):
        assert rrlqr.as_positive_scalar is rrlqr.validation.as_positive_scalar
    with pytest.raises(AttributeError):
        rrlqr.no_such_name  # noqa: B018
    for name in ("vehicles", "baselines", "montecarlo", "tuning", "validation", "robustness_margin",
                 "simplex_samples", "check_gain_for_model"):
        assert name in rrlqr.__all__


def _private_imports(path: Path, room: str):
    """Imports of another room's private modules (``from rrlqr._x import ...``) in one source file."""
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for full in names:
            parts = full.split(".")
            if parts[0] in ROOMS and parts[0] != room and any(p.startswith("_") for p in parts[1:]):
                yield f"{path.relative_to(ROOT)}: {full}"


def test_no_room_imports_another_rooms_private_modules():
    found = [hit for room in ROOMS for path in (ROOT / room).rglob("*.py")
             for hit in _private_imports(path, room)]
    assert not found, found


def test_the_readme_library_example_runs_on_public_names_only():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Library\s+```python\n(.*?)```", text, re.S).group(1)
    assert "._" not in block and "_stability" not in block
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        namespace: dict = {}
        exec(compile(block, "README.md", "exec"), namespace)
    assert namespace["r"].K.shape == (4, 8)
    assert abs(namespace["m"].rho_bar - 1.9129) < 2e-3  # Table 1 of the paper, mu = 1e5
