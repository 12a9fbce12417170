"""The simulated firmware's physics with an injected clock: motion limits, overshoot, standstill, faults."""

from __future__ import annotations

import pytest

from firmware_protocol import AxisState, Command, Flags
from motor_sim.physics import AxisParams, Firmware

YAW = AxisParams(6000.0, 12000.0, -36000, 36000, overshoot_counts=40, noise_counts=2, standstill_ms=50)
PITCH = AxisParams(4000.0, 8000.0, -4500, 9000, overshoot_counts=25, noise_counts=1, standstill_ms=50)
DT = 0.005


def run(fw: Firmware, t: float, until: float, dt: float = DT):
    """Advance in dt slices, yielding (t, yaw pos, yaw vel, pitch pos, pitch vel)."""
    while t < until - 1e-12:
        t += dt
        fw.advance(t)
        yield t, fw.yaw.pos, fw.yaw.vel, fw.pitch.pos, fw.pitch.vel


def test_move_reaches_target_within_limits_of_speed_and_accel():
    fw = Firmware(YAW, PITCH)
    assert fw.handle(Command("MOVE", 9000, -2000), 0.0).ok
    samples = list(run(fw, 0.0, 4.0))
    vy = [s[2] for s in samples]
    vp = [s[4] for s in samples]
    assert max(abs(v) for v in vy) <= YAW.max_speed_counts_s + 1e-6
    assert max(abs(v) for v in vp) <= PITCH.max_speed_counts_s + 1e-6
    for vs, a in ((vy, YAW.accel_counts_s2), (vp, PITCH.accel_counts_s2)):
        assert max(abs(b - c) for b, c in zip([0.0] + vs, vs)) <= a * DT * (1 + 1e-9)
    assert max(abs(s[2]) for s in samples) == pytest.approx(YAW.max_speed_counts_s)  # it did cruise
    assert (fw.yaw.pos, fw.pitch.pos) == (9000.0, -2000.0)
    assert not fw.yaw.moving and not fw.pitch.moving


def test_overshoot_passes_the_target_then_settles_back():
    fw = Firmware(YAW, PITCH)
    fw.handle(Command("MOVE", 5000, 3000), 0.0)
    samples = list(run(fw, 0.0, 4.0))
    assert max(s[1] for s in samples) == pytest.approx(5040.0)
    assert max(s[3] for s in samples) == pytest.approx(3025.0)
    assert samples[-1][1] == 5000.0 and samples[-1][3] == 3000.0
    # downward moves overshoot downward
    fw.handle(Command("MOVE", -1000, 0), 4.0)
    samples = list(run(fw, 4.0, 8.0))
    assert min(s[1] for s in samples) == pytest.approx(-1040.0)
    assert min(s[3] for s in samples) == pytest.approx(-25.0)


def test_overshoot_never_runs_into_a_soft_limit():
    fw = Firmware(YAW, PITCH)
    fw.handle(Command("MOVE", 36000, 9000), 0.0)
    samples = list(run(fw, 0.0, 12.0))
    assert max(s[1] for s in samples) <= 36000 and max(s[3] for s in samples) <= 9000
    st = fw.status(12.0)
    assert st.yaw.has(Flags.LIMIT_HIGH) and st.pitch.has(Flags.LIMIT_HIGH)


def test_standstill_flag_only_after_standstill_ms():
    fw = Firmware(YAW, PITCH)
    assert fw.status(0.0).yaw.standstill  # at rest since power-up
    fw.handle(Command("MOVE", 300, 0), 0.0)
    st = fw.status(0.01)
    assert st.yaw.state == AxisState.MOVING and not st.yaw.standstill
    t = 0.01
    while fw.yaw.moving:
        t += 0.001
        assert not fw.status(t).yaw.standstill
    arrived = t
    assert not fw.status(arrived + 0.049).yaw.standstill
    assert fw.status(arrived + 0.051).yaw.standstill
    assert fw.status(arrived + 0.051).yaw.state == AxisState.IDLE


def test_noise_only_while_moving_and_reproducible():
    def encoder_trace(seed):
        fw = Firmware(YAW, PITCH, seed=seed)
        fw.handle(Command("MOVE", 3000, 0), 0.0)
        return [(fw.status(i * 0.01).yaw.counts, round(fw.yaw.pos)) for i in range(1, 200)]

    a, b = encoder_trace(7), encoder_trace(7)
    assert a == b
    diffs = [c - p for c, p in a]
    assert any(diffs) and max(map(abs, diffs)) <= YAW.noise_counts
    assert a[-1][0] == 3000  # at rest: exact


def test_move_outside_soft_limits_is_refused_and_nothing_moves():
    fw = Firmware(YAW, PITCH)
    r = fw.handle(Command("MOVE", 100, 9001), 0.0)
    assert not r.ok and "pitch" in r.reason and "outside limits" in r.reason
    r = fw.handle(Command("MOVE", -36001, 0), 0.0)
    assert not r.ok and "yaw" in r.reason
    fw.advance(1.0)
    assert fw.yaw.pos == 0.0 and fw.pitch.pos == 0.0 and not fw.yaw.moving


def test_stop_decelerates_within_the_accel_limit():
    fw = Firmware(YAW, PITCH)
    fw.handle(Command("MOVE", 30000, 0), 0.0)
    fw.advance(1.0)
    v = fw.yaw.vel
    assert v == pytest.approx(6000.0)
    assert fw.handle(Command("STOP"), 1.0).ok
    samples = list(run(fw, 1.0, 3.0))
    vs = [v] + [s[2] for s in samples]
    assert max(abs(a - b) for a, b in zip(vs, vs[1:])) <= YAW.accel_counts_s2 * DT * (1 + 1e-9)
    stopped_at = fw.yaw.pos
    assert stopped_at < 30000 and not fw.yaw.moving
    assert fw.status(3.0).yaw.standstill


def test_retarget_mid_move():
    fw = Firmware(YAW, PITCH)
    fw.handle(Command("MOVE", 20000, 0), 0.0)
    fw.advance(0.8)
    fw.handle(Command("MOVE", -2000, 1000), 0.8)
    list(run(fw, 0.8, 10.0))
    assert (fw.yaw.pos, fw.pitch.pos) == (-2000.0, 1000.0)


def test_home_goes_to_zero_and_sets_homed():
    fw = Firmware(YAW, PITCH)
    fw.handle(Command("MOVE", 2000, 1000), 0.0)
    fw.advance(3.0)
    assert not fw.status(3.0).yaw.has(Flags.HOMED)
    assert fw.handle(Command("HOME"), 3.0).ok
    assert fw.status(3.01).yaw.state == AxisState.HOMING
    fw.advance(8.0)
    st = fw.status(8.0)
    assert st.yaw.counts == 0 and st.pitch.counts == 0
    assert st.yaw.has(Flags.HOMED) and st.pitch.has(Flags.HOMED) and st.yaw.state == AxisState.IDLE


def test_fault_stops_the_axis_and_refuses_moves_until_cleared():
    fw = Firmware(YAW, PITCH)
    fw.handle(Command("MOVE", 20000, 2000), 0.0)
    fw.set_fault("yaw", True, 0.5)
    frozen = fw.yaw.pos
    st = fw.status(0.6)
    assert st.yaw.state == AxisState.FAULT and st.yaw.has(Flags.FAULT) and st.yaw.fault
    assert not st.pitch.fault
    for verb in (Command("MOVE", 0, 0), Command("HOME")):
        r = fw.handle(verb, 0.7)
        assert not r.ok and "fault on yaw" in r.reason
    assert fw.handle(Command("STOP"), 0.7).ok  # stopping is always allowed
    fw.advance(2.0)
    assert fw.yaw.pos == frozen
    fw.set_fault("yaw", False, 2.0)
    assert fw.status(2.1).yaw.state == AxisState.IDLE and not fw.status(2.1).yaw.has(Flags.FAULT)
    assert fw.handle(Command("MOVE", 0, 0), 2.1).ok


def test_pitch_can_be_left_out_of_status():
    fw = Firmware(YAW, PITCH, report_pitch=False)
    assert fw.status(0.0).pitch is None


def test_a_long_gap_between_steps_is_integrated_in_slices():
    a, b = Firmware(YAW, PITCH), Firmware(YAW, PITCH)
    for fw in (a, b):
        fw.handle(Command("MOVE", 7000, 3000), 0.0)
    a.advance(1.0)
    list(run(b, 0.0, 1.0, dt=0.001))
    assert a.yaw.pos == pytest.approx(b.yaw.pos, abs=1.0)
