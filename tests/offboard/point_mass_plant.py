"""The README's plant of your own (section "A plant of your own"), as the tests fly it.

``python -m offboard fly --plant tests.offboard.point_mass_plant:factory`` (from the repository's root)
flies it in the embedded mock; ``sitl-mock --plant tests.offboard.point_mass_plant:factory`` serves it.
"""

# --- the README's example, from here to the end of the file -----------------------------------------------
import math

import numpy as np

from sitl_mock import PlantContext, PlantSetpoint, StepResult, resting_on_ground


class PointMass:
    """A point mass whose velocity follows the command as a first-order lag (time constant tau_s)."""

    kind = "point-mass"

    def __init__(self, context: PlantContext, tau_s: float = 0.25, kp_1_s: float = 1.0) -> None:
        self.limits, self.tau_s, self.kp_1_s = context.limits, tau_s, kp_1_s
        self.state = np.zeros(8)  # vn, ve, vd (m/s), yaw rate (rad/s), north, east, down (m), yaw (rad)
        self.accel_ned = np.zeros(3)  # m/s^2
        self.alpha = np.zeros(0)  # no uncertain model behind it
        self.applied = np.zeros(4)  # the velocity command flown: vn, ve, vd, yaw rate
        self.u = np.zeros(4)

    def step(self, setpoint: PlantSetpoint | None, dt: float, *, armed: bool) -> StepResult:
        s = self.state
        if setpoint is None:  # motors off: stay on the ground, fall in the air
            command = np.array([0.0, 0.0, 0.0 if self.on_ground() else self.limits.vertical_m_s, 0.0])
        else:  # a P loop on the position axes, the velocity as its feed-forward
            target = np.where(setpoint.use_position, setpoint.position_m, s[4:7])
            command = np.r_[setpoint.velocity_m_s + self.kp_1_s * (target - s[4:7]), setpoint.yaw_rate_rad_s]
            if not math.isnan(setpoint.yaw_rad):
                command[3] = self.kp_1_s * math.remainder(setpoint.yaw_rad - s[7], 2.0 * math.pi)
            command[2] = max(command[2], -setpoint.max_up_m_s)  # the take-off's climb rate
            command = self.limits.clamp(command)
        before = s[0:3].copy()
        s[0:4] += (command - s[0:4]) * (dt / self.tau_s)
        s[4:7] += s[0:3] * dt
        s[7] = math.remainder(s[7] + s[3] * dt, 2.0 * math.pi)
        if s[6] >= 0.0:  # the ground, at down = 0: no further down
            s[6], s[2] = 0.0, min(s[2], 0.0)
        self.accel_ned = (s[0:3] - before) / dt
        self.applied, self.u = command, command.copy()
        return StepResult(diverged=False)

    def tilt_rad(self, yaw_rad: float) -> tuple[float, float]:
        return 0.0, 0.0  # roll and pitch: a point mass has no attitude

    def body_rates_rad_s(self) -> tuple[float, float, float]:
        return 0.0, 0.0, float(self.state[3])

    def on_ground(self) -> bool:
        return resting_on_ground(self.state)  # down within 2 cm of 0, not climbing


def factory(context: PlantContext) -> PointMass:
    return PointMass(context)
