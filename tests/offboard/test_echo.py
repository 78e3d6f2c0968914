"""The setpoint echo check alone: setpoints sent, the vehicle's POSITION_TARGET_LOCAL_NED, the verdict."""

from __future__ import annotations

import math
import random

import pytest

from offboard import EchoCheck, PositionTargetNed, SetpointEchoMonitor, TargetEcho, VelocitySetpointNed

NAN3 = (math.nan,) * 3
DT = 0.01  # setpoints at 100 Hz
ECHO_EVERY = 10  # echoes at 10 Hz


def eight_velocity(t: float) -> VelocitySetpointNed:
    """A figure 8's velocity (2 m by 1 m, 12 s), with a small yaw rate."""
    w = 2 * math.pi / 12.0
    return VelocitySetpointNed(2.0 * w * math.cos(w * t), 1.0 * 2 * w * math.cos(2 * w * t), 0.0,
                               0.2 * math.sin(w * t))


def echo_of(t: float, sp: VelocitySetpointNed, *, scale_h: float = 1.0) -> TargetEcho:
    """What the vehicle reports when it follows ``sp`` (its horizontal part scaled by ``scale_h``)."""
    return TargetEcho(t, t, NAN3, (sp.north_m_s * scale_h, sp.east_m_s * scale_h, sp.down_m_s), math.nan,
                      sp.yaw_rate_rad_s)


def test_a_lossy_reordered_link_never_makes_a_mismatch():
    """30 % of the setpoints lost on the way up (the vehicle holds the last one that arrived), 30 % of the
    echoes lost on the way down, echoes 0 to 50 ms late and out of order, for 60 s of an 8."""
    rng = random.Random(7)
    mon = SetpointEchoMonitor()
    held: VelocitySetpointNed | None = None
    pending: list[tuple[float, TargetEcho]] = []
    for k in range(6000):
        t = k * DT
        sp = eight_velocity(t)
        mon.sent(t, sp)
        if rng.random() > 0.3:
            held = sp
        if k % ECHO_EVERY == 0 and held is not None and rng.random() > 0.3:
            pending.append((t + rng.uniform(0.0, 0.05), echo_of(t + DT, held)))
        for due in sorted((p for p in pending if p[0] <= t), key=lambda p: p[0]):
            pending.remove(due)
            assert mon.update(due[1]) is None
    assert mon.mismatched == 0 and mon.compared > 300
    assert mon.describe().startswith("active: ")


def test_an_uplink_outage_longer_than_the_window_holds_the_last_setpoint_that_arrived():
    mon = SetpointEchoMonitor()
    last = VelocitySetpointNed(0.8, 0.1, 0.0, 0.0)
    mon.sent(0.0, last)
    for k in range(1, 110):  # 1.1 s of setpoints that never arrive, all different
        mon.sent(k * DT, VelocitySetpointNed(0.8 - 0.01 * k, 0.1, 0.0, 0.0))
    for t in (0.8, 0.9, 1.0, 1.1):  # the vehicle still flies the one of t = 0 (until its failsafe)
        assert mon.update(echo_of(t, last)) is None
    assert mon.mismatched == 0 and mon.compared == 4


def test_the_vehicles_own_speed_limits_are_not_a_mismatch():
    mon = SetpointEchoMonitor()
    for k in range(100):
        t = k * DT
        sp = VelocitySetpointNed(3.0, 4.0, 0.0, 0.0)  # 5 m/s, flown at 2 m/s by a vehicle limited to it
        mon.sent(t, sp)
        if k % ECHO_EVERY == 0:
            assert mon.update(echo_of(t, sp, scale_h=0.4)) is None
    assert mon.mismatched == 0 and mon.compared == 10


@pytest.mark.parametrize("echoed", [(0.0, 0.0, 0.0), (3.0, -4.0, 0.0), (3.0, 4.0, 0.5), (4.0, 3.0, 0.0)],
                         ids=["zero", "mirrored", "climbing", "turned"])
def test_what_no_limit_explains_is_a_mismatch_and_sustained_it_aborts(echoed):
    mon = SetpointEchoMonitor()
    sp = VelocitySetpointNed(3.0, 4.0, 0.0, 0.0)
    causes = []
    for k in range(100):
        t = k * DT
        mon.sent(t, sp)
        if k % ECHO_EVERY == 0:
            causes.append(mon.update(TargetEcho(t, t, NAN3, echoed, math.nan, 0.0)))
    # the third mismatch, 0.2 s after the first, ends it; the two before do not
    assert causes[:2] == [None, None] and causes[2] is not None
    assert "did not send" in causes[2] and "another sender" in causes[2]


def test_a_stranger_interleaving_with_us_is_caught_by_the_count_not_a_run():
    """Every third echo shows the stranger's setpoint (it sends at half our rate): never three in a row."""
    mon = SetpointEchoMonitor()
    stranger = VelocitySetpointNed(0.6, -0.6, 0.1, 0.0)
    cause, k = None, 0
    while cause is None and k < 1000:
        t = k * DT
        sp = eight_velocity(t)
        mon.sent(t, sp)
        if k % ECHO_EVERY == 0:
            cause = mon.update(echo_of(t, stranger if (k // ECHO_EVERY) % 3 == 2 else sp))
        k += 1
    assert cause is not None
    assert k * DT < 1.0  # three stranger echoes (0.2, 0.5, 0.8 s) within the span of 1 s
    assert mon.mismatched == 3


def test_position_targets_compare_positions_not_the_vehicles_own_velocity():
    mon = SetpointEchoMonitor()
    target = PositionTargetNed(1.0, 2.0, -2.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3, 0.0)
    mon.sent(0.0, target)
    # PX4 reports its position loop's velocity there, not our feed-forward: not compared
    assert mon.update(TargetEcho(0.1, 0.1, (1.0, 2.0, -2.0), (0.9, -0.2, 0.1), 0.3, math.nan)) is None
    assert mon.compared == 1 and mon.mismatched == 0
    mon.update(TargetEcho(0.2, 0.2, (1.0, 2.5, -2.0), (0.5, 0.0, 0.0), 0.3, math.nan))  # 0.5 m off
    mon.update(TargetEcho(0.3, 0.3, (1.0, 2.0, -2.0), (0.5, 0.0, 0.0), 1.3, math.nan))  # 1 rad off in yaw
    assert mon.mismatched == 2


def test_a_position_target_where_we_sent_a_velocity_is_not_ours():
    mon = SetpointEchoMonitor()
    mon.sent(0.0, VelocitySetpointNed(0.5, 0.0, 0.0, 0.0))
    mon.update(TargetEcho(0.1, 0.1, (3.0, 3.0, -2.0), NAN3, math.nan, math.nan))
    assert mon.mismatched == 1


def test_echoes_without_a_common_field_or_out_of_order_are_skipped():
    mon = SetpointEchoMonitor()
    assert mon.update(TargetEcho(0.0, 0.0, NAN3, (1.0, 0.0, 0.0), math.nan, math.nan)) is None  # nothing sent
    mon.sent(0.0, VelocitySetpointNed(0.5, 0.0, 0.0, 0.0))
    assert mon.update(TargetEcho(0.1, 0.1, NAN3, NAN3, 0.4, math.nan)) is None  # a yaw only: we sent none
    assert mon.compared == 0 and not mon.active
    assert mon.describe().startswith("inactive: ")
    mon.update(TargetEcho(0.3, 0.3, NAN3, (0.5, 0.0, 0.0), math.nan, 0.0))
    mon.update(TargetEcho(0.2, 0.2, NAN3, (9.0, 0.0, 0.0), math.nan, 0.0))  # older than the last: ignored
    assert mon.compared == 1 and mon.mismatched == 0


def test_the_target_echo_reads_the_type_mask_and_nulls():
    e = TargetEcho.from_message(1.0, 2.0, 0x05C7, (5.0, None, 1.0), (0.1, 0.2, math.inf), 0.7, None)
    assert all(math.isnan(v) for v in e.position_ned_m)  # ignored by the mask
    assert e.velocity_ned_m_s[:2] == (0.1, 0.2) and math.isnan(e.velocity_ned_m_s[2])  # inf: not a value
    assert math.isnan(e.yaw_rad) and math.isnan(e.yaw_rate_rad_s)  # yaw ignored by the mask, rate null


@pytest.mark.parametrize("bad", [dict(window_s=0.0), dict(velocity_tol_m_s=math.nan), dict(mismatches=1),
                                 dict(mismatches=2.5), dict(span_s=0.1, sustain_s=0.2)])
def test_bad_echo_checks_are_rejected(bad):
    with pytest.raises(ValueError):
        EchoCheck(**bad)
