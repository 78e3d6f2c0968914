"""A smooth time warp: the clock of a motion that starts and ends at rest.

The warped time ``s(t)`` runs at rate ``s'(t) = r(t / T_r)`` during a ramp of ``T_r`` seconds, at rate 1
while cruising for ``T_c`` seconds, and at rate ``r((T - t) / T_r)`` during the final ramp
(``T = 2 T_r + T_c``), where ``r(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` is the quintic smooth step
(``r, r', r''`` vanish at ``tau = 0`` and ``r = 1, r' = r'' = 0`` at ``tau = 1``). Any motion ``p(s)``
evaluated along ``s(t)`` therefore starts and stops with zero velocity and zero acceleration, and its
velocity, acceleration and jerk are continuous. Everything is analytic:
``s = T_r (5/2 tau^4 - 3 tau^5 + tau^6)`` during the first ramp, so the warp covers ``T_r + T_c`` seconds
of unwarped time in total.
"""

from __future__ import annotations

import numpy as np

__all__ = ["smooth_step", "warp"]


def smooth_step(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic smooth step on ``[0, 1]`` (clamped outside): value, first and second derivative.

    Parameters
    ----------
    tau : (...) ndarray
        Normalized time.

    Returns
    -------
    r, dr, ddr : (...) ndarray
        ``10 tau^3 - 15 tau^4 + 6 tau^5`` and its derivatives with respect to ``tau``.
    """
    x = np.clip(tau, 0.0, 1.0)
    r = x**3 * (10.0 + x * (-15.0 + 6.0 * x))
    dr = 30.0 * x**2 * (1.0 - x) ** 2
    ddr = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return r, dr, ddr


def _ramp_integral(tau: np.ndarray) -> np.ndarray:
    """``int_0^tau r``: ``5/2 tau^4 - 3 tau^5 + tau^6`` (tau in [0, 1])."""
    return tau**4 * (2.5 + tau * (-3.0 + tau))


def warp(t: np.ndarray, *, ramp_s: float, cruise_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Warped time ``s(t)`` and its first two derivatives.

    Parameters
    ----------
    t : (...) ndarray
        Time, s. Before 0 the warp holds ``s = 0``; after ``2 ramp_s + cruise_s`` it holds
        ``s = ramp_s + cruise_s``.
    ramp_s : float
        Duration of each ramp, s, ``>= 0`` (0 gives an abrupt start and stop: ``s' = 1`` at once).
    cruise_s : float
        Duration at full rate, s, ``>= 0``.

    Returns
    -------
    s : (...) ndarray
        Warped time, s.
    s_dot : (...) ndarray
        ``ds/dt`` (dimensionless, in [0, 1]).
    s_ddot : (...) ndarray
        ``d2s/dt2``, 1/s.
    """
    t = np.asarray(t, dtype=float)
    total = 2.0 * ramp_s + cruise_s
    if ramp_s == 0.0:
        inside = (t >= 0.0) & (t <= total)
        s = np.clip(t, 0.0, total)
        return s, inside.astype(float), np.zeros_like(t)
    up = t < ramp_s
    down = t > ramp_s + cruise_s
    tau_up = np.clip(t / ramp_s, 0.0, 1.0)
    tau_dn = np.clip((total - t) / ramp_s, 0.0, 1.0)
    r_up, dr_up, _ = smooth_step(tau_up)
    r_dn, dr_dn, _ = smooth_step(tau_dn)
    s_end = ramp_s + cruise_s
    s = np.where(up, ramp_s * _ramp_integral(tau_up),
                 np.where(down, s_end - ramp_s * _ramp_integral(tau_dn), 0.5 * ramp_s + (t - ramp_s)))
    s_dot = np.where(up, r_up, np.where(down, r_dn, 1.0))
    s_ddot = np.where(up, dr_up / ramp_s, np.where(down, -dr_dn / ramp_s, 0.0))
    return s, s_dot, s_ddot
