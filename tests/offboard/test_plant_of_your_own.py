"""A plant of your own, through the public interface only: the README's point mass, flown by ``offboard fly``.

The plant is defined in this directory (``point_mass_plant.py``, the README's example to the letter) and
given to the embedded mock as ``--plant tests.offboard.point_mass_plant:factory``, the form a user's own
module takes; the mock's start line names it, and the landing detector asks it where the ground is.
"""

from __future__ import annotations

import asyncio
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from point_mass_plant import PointMass, factory

from rrlqr.vehicles import get_vehicle
from sitl_mock import (
    FixedAlpha,
    Limits,
    MockConfig,
    MockVehicle,
    Plant,
    PlantContext,
    PlantOptions,
    StepResult,
    make_plant,
)
from sitl_mock._vehicle import Params, SimVehicle

ROOT = Path(__file__).resolve().parents[2]
PLANT = "tests.offboard.point_mass_plant:factory"


def test_the_readme_example_is_the_plant_flown_here():
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("### A plant of your own"):]
    block = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    source = (ROOT / "tests" / "offboard" / "point_mass_plant.py").read_text()
    example = source[source.index("\n", source.index("# --- the README's example")) + 1:]
    assert block == example
    assert 20 <= len(block.splitlines()) <= 70  # a few dozen lines


def test_offboard_fly_flies_a_plant_of_your_own_to_the_end():
    out = subprocess.run([sys.executable, "-m", "offboard", "fly", "--plant", PLANT, "--fast", "--quiet",
                          "--json"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    assert summary["completed"] and summary["landed_confirmed"], summary
    assert summary["vehicle"].startswith(f"embedded mock: point-mass plant from {PLANT}"), summary["vehicle"]
    assert summary["rms_position_error_m"] < 0.1


def test_the_mock_names_the_plant_it_flies_on_its_start_line():
    proc = subprocess.Popen([sys.executable, "-m", "sitl_mock", "--url", "udpin://127.0.0.1:0", "--plant",
                             PLANT, "--speed", "fast"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=ROOT)
    try:
        line = proc.stdout.readline()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    assert line.startswith(f"sitl-mock: point-mass plant from {PLANT}, listening on 127.0.0.1:"), line


@pytest.mark.parametrize(("spec", "words"), [("tests.offboard.no_such_module:factory", "cannot import"),
                                             ("tests.offboard.point_mass_plant:nothing", "has no nothing"),
                                             ("tests.offboard.point_mass_plant:math", "not a plant factory")])
def test_a_factory_that_cannot_be_had_is_one_line_and_exit_2(spec, words):
    out = subprocess.run([sys.executable, "-m", "sitl_mock", "--url", "udpin://127.0.0.1:0", "--plant", spec],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and words in out.stderr, out.stderr


def _context(dt: float = 0.01) -> PlantContext:
    vehicle = get_vehicle("px4")
    return PlantContext(dt, Limits(), vehicle, FixedAlpha(np.full(4, 0.25)), np.random.default_rng(0),
                        np.zeros(8))


def test_the_example_implements_the_protocol():
    plant = factory(_context())
    assert isinstance(plant, Plant) and plant.kind == "point-mass"
    result = plant.step(None, 0.01, armed=False)
    assert isinstance(result, StepResult) and not result.diverged and plant.on_ground()


async def test_mock_vehicle_takes_a_plant_object_a_factory_or_a_name():
    by_name = MockVehicle(MockConfig(url="udpin://127.0.0.1:0", plant=PLANT))  # imported by its module path
    assert type(by_name.plant).__name__ == "PointMass"
    assert by_name.plant_description == f"point-mass plant from {PLANT}"
    by_class = MockVehicle(MockConfig(url="udpin://127.0.0.1:0"), plant=PointMass)
    obj = PointMass(_context())
    by_object = MockVehicle(MockConfig(url="udpin://127.0.0.1:0"), plant=obj)
    assert isinstance(by_class.plant, PointMass) and by_object.plant is obj
    assert by_object.plant_description == "point-mass plant"
    options = PlantOptions(kind=PLANT)
    made = make_plant(options, get_vehicle("px4"), FixedAlpha(np.full(4, 0.25)), limits=Limits(),
                      process_noise=np.zeros(8), rng=np.random.default_rng(0),
                      wind_rng=np.random.default_rng(1))
    assert type(made).__name__ == "PointMass"
    with pytest.raises(ValueError, match="not both"):
        MockVehicle(MockConfig(url="udpin://127.0.0.1:0", plant="multirotor"), plant=PointMass)
    with pytest.raises(ValueError, match=r"is not a sitl_mock\.Plant: it has no .*on_ground"):
        MockVehicle(MockConfig(url="udpin://127.0.0.1:0"), plant=lambda context: object())
    with pytest.raises(ValueError, match="apply to the multirotor plant"):
        PlantOptions(kind=PLANT, wind="dryden:2")
    async with MockVehicle(MockConfig(url="udpin://127.0.0.1:0", speed="fast"), plant=PointMass) as vehicle:
        await asyncio.sleep(0.05)
        assert vehicle.truth().landed_state == "ON_GROUND"


class DeckPlant(PointMass):
    """The point mass on a deck 1 m above the take-off point's level: its ground is at down = -1 m."""

    kind = "deck"
    DECK_DOWN_M = -1.0

    def __init__(self, context: PlantContext) -> None:
        super().__init__(context)
        self.state[6] = self.DECK_DOWN_M

    def step(self, setpoint, dt, *, armed):
        result = super().step(setpoint, dt, armed=armed)
        s = self.state
        if s[6] >= self.DECK_DOWN_M:
            s[6], s[2] = self.DECK_DOWN_M, min(s[2], 0.0)
        return result

    def on_ground(self) -> bool:
        return bool(self.state[6] >= self.DECK_DOWN_M - 0.02 and self.state[2] >= -0.05)


def test_the_landing_detector_asks_the_plant_where_the_ground_is():
    """A vehicle that lands on a deck 1 m up is landed there, and disarms: the state machine never tests
    ``down >= 0`` itself (with that test it would hover over the deck, never landed)."""
    t = [0.0]
    vehicle = get_vehicle("px4")
    limits = Limits()
    sim = SimVehicle(vehicle, FixedAlpha(np.full(4, 0.25)), limits=limits,
                     params=Params(offboard_loss_timeout_s=1.0, failsafe="hold", limits=limits),
                     now=lambda: t[0], process_noise=np.zeros(8), rng=np.random.default_rng(0),
                     plant=DeckPlant(_context()))

    def run(seconds: float) -> None:
        for _ in range(round(seconds / sim.dt)):
            t[0] += sim.dt
            sim.step()

    run(0.1)
    assert sim.landed_state == "ON_GROUND"
    assert sim.arm() == 0 and sim.takeoff(2.0) == 0
    run(8.0)
    assert sim.landed_state == "IN_AIR" and math.isclose(sim.state[6], -2.0, abs_tol=0.15), sim.state
    assert sim.land() == 0
    run(10.0)
    assert sim.state[6] == DeckPlant.DECK_DOWN_M and sim.landed_state == "ON_GROUND" and not sim.armed
