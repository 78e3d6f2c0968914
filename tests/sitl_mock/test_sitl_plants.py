"""The plant interface: a linear plant whose model state is not the vehicle layout (history states)."""

from __future__ import annotations

import numpy as np
import pytest

from rrlqr import PolytopicModel
from rrlqr.vehicles import get_vehicle
from sitl_mock import FixedAlpha, Limits, LinearPlant, PlantSetpoint


def _delayed(vm) -> tuple[PolytopicModel, np.ndarray]:
    """The vehicle model with a one-step input delay: x = [s (8); u_prev (4)], reported s = [I8 0] x."""
    m = vm.model
    Z84, Z48, Z44 = np.zeros((8, 4)), np.zeros((4, 8)), np.zeros((4, 4))

    def F(Fi, Gi):
        return np.block([[Fi, Gi], [Z48, Z44]])

    G0 = np.vstack([Z84, np.eye(4)])
    model = PolytopicModel(F(m.F0, m.G0), G0, [F(Fi, Gi) for Fi, Gi in zip(m.F, m.G, strict=True)],
                           [np.zeros((12, 4)) for _ in m.G], m.dt)
    return model, np.hstack([np.eye(8), np.zeros((8, 4))])


def test_a_model_with_history_states_is_flown_through_its_output_map() -> None:
    vm = get_vehicle("px4")
    alpha = np.full(vm.model.V, 1.0 / vm.model.V)
    model, out = _delayed(vm)
    plant = LinearPlant(vm, FixedAlpha(alpha), limits=Limits(), process_noise=np.zeros(12),
                        rng=np.random.default_rng(0), model=model, output=out)
    climb = PlantSetpoint(np.full(3, np.nan), np.array([1.0, 0.5, -1.0]), np.zeros(3), np.nan, 0.2,
                          np.ones(4, dtype=bool))
    s = np.zeros(8)
    u = vm.input_from_setpoint(np.array([1.0, 0.5, -1.0, 0.2]))
    for k in range(50):
        plant.step(climb, vm.dt, armed=True)
        s = vm.model.step(s, u if k > 0 else np.zeros(4), alpha)  # the same input, one step late
        np.testing.assert_allclose(plant.state, s, rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(plant.state, out @ plant.x)
    assert plant.x.shape == (12,) and plant.state[6] < -0.2


def test_a_larger_model_needs_an_output_map() -> None:
    vm = get_vehicle("px4")
    model, _ = _delayed(vm)
    with pytest.raises(ValueError, match="output map"):
        LinearPlant(vm, FixedAlpha(np.full(vm.model.V, 0.25)), limits=Limits(), process_noise=np.zeros(12),
                    rng=np.random.default_rng(0), model=model)
