"""drake-franka-driver's torque mode (``drake_anc.hardware.franka_driver``):
each rule of ``franka_driver.cc`` (0a42044) against its stated behaviour.
First the loop alone in a Simulator (its inputs fixed, an injected wall
clock, commands on its ``messages`` input), then on the Panda's station (the
drives, the arm adding gravity, an in-process stand-in controller over
``memq://``), then ``apps/robot.py --driver franka`` for 2 s in real time
against a stand-in controller answering each status over UDP."""

import json
import math
import random
import struct
import subprocess
import time

import numpy as np
import pytest
from drake import lcmt_panda_command, lcmt_panda_status, lcmt_scope
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator

from app_support import REPO, app_command, assert_one_line, run_here
from franka_support import PANDA_QUIET

from drake_anc.cli.common import EXIT_BAD_INPUT, EXIT_OK
from drake_anc.hardware import franka_driver as fd
from drake_anc.hardware import messages as msg
from drake_anc.scenario import load_scenario

#: The real-time process tests run on one pytest-xdist worker, one after the other
#: (``--dist loadgroup``): two of them at once overload two cores.
pytestmark = pytest.mark.xdist_group("realtime")

H = fd.PERIOD
EPOCH = 1_700_000_000_000_000
GRAVITY = np.array([1.0, -2.0, 3.0, -4.0, 0.5, -0.25, 0.125])
LIMITS = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
RATE = np.full(7, 1000.0)
Q = np.array([0.1, -0.3, 0.2, -2.0, 0.1, 1.9, 0.7])
V = np.array([0.5, -1.0, 1.5, -0.2, 0.3, -0.4, 1.0])
POSE = np.array([0.3, 0.1, 0.5, 1.0, 0.0, 0.0, 0.0])
A_30HZ = fd.low_pass_gain(30.0, H)

#: The Panda without Section V's disturbance: at rest, gravity compensated, nothing moves it.


def command(utime, torque, mode=fd.CONTROL_MODE_TORQUE, position=(), velocity=()):
    """An ``lcmt_panda_command`` as any sender may write it (the generated encoder)."""
    c = lcmt_panda_command()
    c.utime = int(utime)
    c.num_joint_position, c.joint_position = len(position), list(position)
    c.num_joint_velocity, c.joint_velocity = len(velocity), list(velocity)
    c.num_joint_torque, c.joint_torque = len(torque), [float(x) for x in torque]
    c.control_mode_expected = mode
    return c.encode()


class ManualClock:
    """A wall clock the test sets (us since the epoch)."""

    def __init__(self, now=EPOCH):
        self.now = now

    def __call__(self, offset):
        return self.now


class Loop:
    """A FrankaTorqueLoop alone in a Simulator: its inputs fixed, its LCM
    ``memq://``; ``step(*messages)`` runs exactly one tick (at the next
    ``k h``) with those messages received before it, and returns the
    statuses it published."""

    def __init__(self, clock=None, jitter=fd.NO_JITTER, **kwargs):
        self.lcm = DrakeLcm("memq://")
        self.statuses, self.truths = [], []
        self.lcm.Subscribe("PANDA_STATUS", lambda d: self.statuses.append(lcmt_panda_status.decode(d)))
        self.lcm.Subscribe("PANDA_GROUND_TRUTH_POSE", lambda d: self.truths.append(lcmt_scope.decode(d)))
        options = dict(torque_limits=LIMITS, torque_rate_limits=RATE, low_pass_hz=30.0, gravity=lambda q: GRAVITY,
                       joint_lower=np.full(7, -2.5), joint_upper=np.full(7, 2.5), velocity_limits=np.full(7, 2.0))
        options.update(kwargs)
        self.system = fd.FrankaTorqueLoop(self.lcm, fd.FrankaChannels(), clock=clock or fd.SimulatedWallClock(EPOCH),
                                          jitter=jitter, **options)
        self.simulator = Simulator(self.system)
        self.context = self.simulator.get_mutable_context()
        self.set(q=Q, v=V, y=np.zeros(7), external=np.zeros(7))
        self.system.GetInputPort("tool_pose").FixValue(self.context, POSE)
        self.system.GetInputPort("messages").FixValue(self.context, [])
        self.simulator.Initialize()
        self.k = 0

    def set(self, q=None, v=None, y=None, external=None):
        if q is not None or v is not None:
            self.q = self.q if q is None else np.asarray(q, dtype=float)
            self.v = self.v if v is None else np.asarray(v, dtype=float)
            self.system.GetInputPort("joint_state").FixValue(self.context, np.concatenate([self.q, self.v]))
        if y is not None:
            self.y = np.asarray(y, dtype=float)
            self.system.GetInputPort("drive_torque").FixValue(self.context, self.y)
        if external is not None:
            self.system.GetInputPort("external_torque").FixValue(self.context, np.asarray(external, dtype=float))

    def step(self, *messages):
        self.system.GetInputPort("messages").FixValue(self.context, list(messages))
        before = len(self.statuses)
        self.simulator.AdvanceTo((self.k + 0.5) * H)
        self.k += 1
        self.lcm.HandleSubscriptions(0)
        return self.statuses[before:]

    def actuation(self):
        return self.system.GetOutputPort("actuation").Eval(self.context)

    def counters(self):
        return self.system.counters(self.context)

    def ended(self):
        return self.system.ended(self.context)


# ================================================================ the loop alone

def test_each_status_is_stamped_with_the_wall_clock_and_the_robots_own_time():
    """franka_driver.cc:692-693 ``utime`` = system_clock in us; :737
    ``robot_utime = state.time.toMSec() * 1000``; the PC's jitter moves the
    first, never the second; every status says kMove."""
    jitter = fd.PcJitter(sigma_us=30.0, late_probability=0.05, seed=7)
    loop = Loop(jitter=jitter)
    loop.set(external=np.full(7, 0.25))
    for _ in range(300):
        assert len(loop.step()) == 1
    s = loop.statuses
    k = np.arange(300)
    delays = jitter.delays(0, 300)
    assert np.all((delays >= 0) & (delays < 0.9 * H))
    np.testing.assert_array_equal([m.utime for m in s], EPOCH + np.round((k * H + delays) * 1e6).astype(int))
    np.testing.assert_array_equal([m.robot_utime for m in s], k * 1000)
    interval = np.diff([m.utime for m in s])
    assert interval.std() > 10 and interval.max() > 1200 and interval.min() < 1000  # late ticks among them
    assert {m.robot_mode for m in s} == {lcmt_panda_status.kMove}
    last = s[-1]
    assert last.num_joints == 7
    np.testing.assert_array_equal(last.joint_position, Q)
    np.testing.assert_array_equal(last.joint_velocity, V)
    np.testing.assert_array_equal(last.joint_torque_desired, np.zeros(7))  # tau_J_d: the drives' torque
    np.testing.assert_array_equal(last.joint_torque, GRAVITY)  # tau_J: the drives' torque + g(q)
    np.testing.assert_array_equal(last.joint_torque_external, np.full(7, 0.25))
    # The ground truth, with the same stamps, for a motion-capture process (not the driver's).
    assert len(loop.truths) == 300
    assert [m.utime for m in loop.truths] == [m.utime for m in s]
    np.testing.assert_array_equal(np.array([m.value for m in loop.truths])[:, :7], np.tile(POSE, (300, 1)))
    np.testing.assert_array_equal(np.array([m.value for m in loop.truths])[:, 7], k * 1000)
    # The jitter is seeded: tick k's delay depends on (seed, k) only.
    again = fd.PcJitter(sigma_us=30.0, late_probability=0.05, seed=7)
    assert again.delay(5000) == jitter.delay(5000) and again.delay(3) == delays[3]
    assert fd.PcJitter(sigma_us=30.0, late_probability=0.05, seed=8).delay(3) != delays[3]


def test_the_status_and_ground_truth_encoders_equal_the_generated_ones():
    rng = np.random.default_rng(1)
    q, v, q_d, tau_J, tau_J_d, tau_ext = rng.normal(size=(6, 7))
    m = lcmt_panda_status()
    m.utime, m.num_joints = EPOCH + 17, 7
    m.joint_position, m.joint_position_desired, m.joint_velocity = list(q), list(q_d), list(v)
    m.joint_velocity_desired = m.joint_acceleration_desired = [0.0] * 7
    m.joint_torque, m.joint_torque_desired, m.joint_torque_external = list(tau_J), list(tau_J_d), list(tau_ext)
    m.control_command_success_rate, m.robot_mode, m.robot_utime, m.control_mode = 0.37, 2, 123000, 0
    assert fd.encode_franka_status(EPOCH + 17, q, v, q_d, tau_J, tau_J_d, tau_ext, 0.37, 2, 123000) == m.encode()
    scope = lcmt_scope()
    scope.utime, scope.size, scope.value = EPOCH + 17, 8, list(POSE) + [123000.0]
    assert fd.encode_ground_truth(EPOCH + 17, POSE, 123000) == scope.encode()


def test_in_real_time_the_stamp_is_the_system_clock():
    loop = Loop(clock=fd.system_clock)
    before = time.time_ns() // 1000
    status, = loop.step()
    after = time.time_ns() // 1000
    assert before <= status.utime <= after and status.robot_utime == 0


def test_a_command_is_applied_at_the_next_tick_and_held_until_a_newer_one_arrives():
    """:619-622 publish, then poll without waiting; :687 each message
    replaces the held command; nothing but the expiry drops it."""
    loop = Loop()
    s0, = loop.step()
    np.testing.assert_array_equal(loop.actuation(), -fd.KD * V)  # no command yet
    tau1 = np.arange(1.0, 8.0)
    s1, = loop.step(command(s0.utime, tau1))  # the answer to status 0, received before tick 1
    np.testing.assert_array_equal(loop.actuation(), tau1)
    assert s1.utime > s0.utime
    for _ in range(3):
        loop.step()
        np.testing.assert_array_equal(loop.actuation(), tau1)  # held
    # The last message received wins, whatever its stamp (the driver keeps no order).
    tau2, tau3 = np.full(7, 2.0), np.full(7, 3.0)
    newest = loop.statuses[-1].utime
    loop.step(command(newest, tau2), command(s0.utime, tau3))
    np.testing.assert_array_equal(loop.actuation(), tau3)
    # What LCM cannot decode never reaches the driver's handler.
    loop.step(command(loop.statuses[-1].utime, tau2), b"\x00" * 40, command(1, tau1)[:-3])
    np.testing.assert_array_equal(loop.actuation(), tau2)
    c = loop.counters()
    assert c["received"] == 6 and c["undecodable"] == 2 and c["replaced"] == 4 and c["expired"] == 0
    assert c["damping_ticks"] == 1 and c["command_ticks"] == 6


def test_a_command_older_than_expire_sec_is_dropped_into_gravity_compensation_and_damping():
    """:628-636 ``|now - command.utime| > expire_usec``: dropped (command_
    and command_prev_ reset); :645-652 then ``-kd v`` (the arm adds
    gravity) until a newer command; the check comes before the mode checks."""
    clock = ManualClock()
    loop = Loop(clock=clock)
    assert loop.system.expire_us == 100000
    loop.step()
    tau = np.full(7, 1.5)
    loop.step(command(EPOCH - 100000, tau))  # exactly expire_sec old: kept (strictly greater drops)
    np.testing.assert_array_equal(loop.actuation(), tau)
    clock.now += 1  # the held command is now 100.001 ms old
    loop.step()
    np.testing.assert_array_equal(loop.actuation(), -fd.KD * V)
    clock.now += 10_000_000  # back in time does not bring it back: it was dropped
    loop.step()
    np.testing.assert_array_equal(loop.actuation(), -fd.KD * V)
    loop.step(command(clock.now + 100001, tau))  # from the future, as far: dropped too
    np.testing.assert_array_equal(loop.actuation(), -fd.KD * V)
    loop.step(command(clock.now + 99999, tau))
    np.testing.assert_array_equal(loop.actuation(), tau)
    # A stale command of the wrong mode is dropped for its age before it is looked at: no exception.
    loop.step(command(clock.now - 200000, tau, mode=lcmt_panda_status.CONTROL_MODE_POSITION))
    assert loop.ended() is None
    np.testing.assert_array_equal(loop.actuation(), -fd.KD * V)
    assert loop.counters()["expired"] == 3


def test_a_held_command_expires_exactly_expire_sec_after_its_stamp():
    loop = Loop()
    s0, = loop.step()
    loop.step(command(s0.utime, np.ones(7)))
    modes = []
    for _ in range(120):
        loop.step()
        modes.append(loop.system.GetOutputPort("loop_status").Eval(loop.context)[2])
    first_damping = 2 + modes.index(0.0)  # the tick index
    assert (loop.statuses[first_damping].utime - s0.utime) == 101000  # the first tick more than 0.1 s after
    assert all(m == 0.0 for m in modes[first_damping - 2:])


def test_the_damping_law_and_the_gravity_conventions():
    """:201 kd; :666-677 ``--remove_gravity_compensation``: the command
    includes gravity, ``g(q)`` is subtracted (the flag's documented meaning)."""
    np.testing.assert_array_equal(fd.KD, [37.5, 50.0, 37.5, 25.0, 5.0, 3.75, 2.5])
    tau = np.array([5.0, -4.0, 3.0, -2.0, 1.0, -0.5, 0.25])
    plain = Loop()
    s0, = plain.step()
    np.testing.assert_array_equal(plain.actuation(), -fd.KD * V)
    plain.step(command(s0.utime, tau))
    np.testing.assert_array_equal(plain.actuation(), tau)  # the arm adds g(q) itself
    whole = Loop(remove_gravity_compensation=True)
    s0, = whole.step()
    np.testing.assert_array_equal(whole.actuation(), -fd.KD * V)  # the damping has no gravity to remove
    whole.step(command(s0.utime, tau))
    np.testing.assert_array_equal(whole.actuation(), tau - GRAVITY)


BAD_COMMANDS = {
    "position mode": (dict(mode=lcmt_panda_status.CONTROL_MODE_POSITION), 655),
    "velocity mode": (dict(mode=lcmt_panda_status.CONTROL_MODE_VELOCITY), 655),
    "positions given": (dict(position=[0.0] * 7), 658),
    "velocities given": (dict(velocity=[0.0] * 7), 659),
}


@pytest.mark.parametrize("torques", [6, 8], ids=["6 torques", "8 torques"])
def test_a_command_of_the_wrong_size_ends_the_control_loop(torques):
    _ends_the_loop(dict(torque=np.ones(torques)), 660)


@pytest.mark.parametrize("name", list(BAD_COMMANDS))
def test_a_command_of_the_wrong_mode_ends_the_control_loop(name):
    options, line = BAD_COMMANDS[name]
    _ends_the_loop(options, line)


def _ends_the_loop(options, line):
    """:655-660 DRAKE_THROW_UNLESS; :317-329 the catch: recovery, the loop
    is over; the status of that tick went out (kMove) before the poll, none
    after."""
    loop = Loop()
    s0, = loop.step()
    loop.step(command(s0.utime, np.ones(7)))
    torque = options.pop("torque", np.ones(7))
    published = loop.step(command(loop.statuses[-1].utime, torque, **options))
    assert len(published) == 1 and published[0].robot_mode == lcmt_panda_status.kMove
    reason, joint, value = loop.ended()
    assert reason == "wrong_command" and value == line
    assert f"franka_driver.cc:{line}" in loop.system.end_message(loop.context)
    np.testing.assert_array_equal(loop.actuation(), -fd.KD * V)
    status = loop.system.GetOutputPort("loop_status").Eval(loop.context)
    assert status[0] == 1 and fd.END_REASONS[int(status[1])] == "wrong_command"
    ticks = status[5]
    for _ in range(3):
        assert loop.step() == []  # control is over: nothing more is published
    assert loop.system.GetOutputPort("loop_status").Eval(loop.context)[5] == ticks


def test_a_non_finite_torque_ends_the_control_loop():
    """It passes the driver's checks; libfranka's lowpassFilter (cutoff
    below 1000 Hz) or limitRate throws std::invalid_argument."""
    loop = Loop()
    s0, = loop.step()
    loop.step(command(s0.utime, [0.0, 0.0, np.nan, 0.0, 0.0, 0.0, 0.0]))
    assert loop.ended()[:2] == ("non_finite", 2)


def test_a_torque_beyond_a_joints_limit_after_the_filter_and_the_rate_limit_is_a_reflex():
    """libfranka filters (30 Hz, against tau_J_d) and rate-limits (1000 N m/s)
    what the callback returns; beyond the joint's limit the Control stops."""
    loop = Loop()
    s0, = loop.step()
    y = np.zeros(7)
    y[4] = 10.5
    loop.set(y=y)
    tau = np.zeros(7)
    tau[4] = 100.0
    loop.step(command(s0.utime, tau))  # 10.5 + min(a 89.5, 1) = 11.5 < 12: on
    assert loop.ended() is None
    np.testing.assert_allclose(loop.system.drive(y, tau)[4], 11.5)
    y[4] = 11.5
    loop.set(y=y)
    published = loop.step()  # 12.5 > 12
    assert len(published) == 1  # this tick's status went out before the Control refused the torque
    reason, joint, value = loop.ended()
    assert (reason, joint) == ("torque_limit", 4) and value == pytest.approx(12.5)
    assert loop.step() == []


@pytest.mark.parametrize("what", ["position", "velocity", "collision"])
def test_the_arms_reflexes_end_the_control_loop_before_the_callback(what):
    """A joint limit, a joint speed limit, an external torque over the
    collision threshold the driver sets (:352-356, 100 N m): the state says
    kReflex, libfranka throws before calling back: no status that tick."""
    loop = Loop()
    loop.step()
    q, v, external = Q.copy(), V.copy(), np.zeros(7)
    if what == "position":
        q[2] = 2.5001
    elif what == "velocity":
        v[1] = -2.0001
    else:
        external[3] = 99.9
        loop.set(external=external)
        assert len(loop.step()) == 1 and loop.ended() is None  # under the threshold
        external[3] = 100.1
    loop.set(q=q, v=v, external=external)
    assert loop.step() == []
    reason, joint, _ = loop.ended()
    assert reason == {"position": "joint_position_limit", "velocity": "joint_velocity_limit",
                      "collision": "collision"}[what]
    assert joint == {"position": 2, "velocity": 1, "collision": 3}[what]


def test_the_success_rate_is_the_share_of_the_last_100_ticks_answering_the_previous_status():
    """``control_command_success_rate`` (every status): the share of the
    last 100 ticks (fewer at the start) whose command answered the previous
    tick's status (its utime echoed)."""
    loop = Loop()
    rng = random.Random(3)
    answered = []  # per tick, by this test's own bookkeeping
    messages = []
    for k in range(260):
        published = loop.step(*messages)
        held = loop.system.GetOutputPort("loop_status").Eval(loop.context)[3]
        answered.append(k > 0 and held == loop.statuses[k - 1].utime)
        assert len(published) == 1
        # the next tick's message: the answer to this status, to an older one (late), or none
        choice = rng.random()
        if choice < 0.6:
            messages = [command(published[0].utime, np.zeros(7))]
        elif choice < 0.8 and k > 0:
            messages = [command(loop.statuses[k - 1].utime, np.zeros(7))]
        else:
            messages = []
    rates = [m.control_command_success_rate for m in loop.statuses]
    expected = [0.0] + [float(np.mean(answered[max(0, k - 100):k])) for k in range(1, 260)]
    np.testing.assert_allclose(rates, expected, rtol=0, atol=1e-12)
    assert 0.3 < rates[-1] < 0.8  # a mixture, as drawn
    assert loop.counters()["answered_ticks"] == sum(answered)


# ================================================================ on the Panda's station

@pytest.fixture(scope="module")
def quiet():
    return load_scenario(data=PANDA_QUIET)


def side_of(scenario, **config):
    lcm = DrakeLcm("memq://")
    side = fd.build_franka_side(scenario, lcm, fd.FrankaDriverConfig(**config), realtime=False)
    statuses = []
    lcm.Subscribe("PANDA_STATUS", lambda d: statuses.append(lcmt_panda_status.decode(d)))
    return lcm, side, statuses


def test_without_a_controller_the_arm_stays_in_gravity_compensation_and_damping(quiet):
    """The arm adds its own gravity: with no command (``-kd v``) it holds
    its start pose, tick after tick, for as long as it runs."""
    lcm, side, statuses = side_of(quiet)
    assert side.step(800) == 800
    lcm.HandleSubscriptions(0)
    assert len(statuses) == 800 and side.counters()["damping_ticks"] == 800
    np.testing.assert_array_equal(statuses[-1].joint_position_desired, side.resolved.robot.initial_positions)
    x = side.logs()["plant_state"]
    assert np.abs(x[:, :7] - x[0, :7]).max() < 1e-9 and np.abs(x[:, 7:]).max() < 1e-9
    report = side.report()
    assert report["mode"] == "damping" and report["control_ended"] is None
    assert "gravity compensation and damping" in report["controller_lost"]


def test_an_in_process_controller_is_answered_one_tick_late_and_its_whole_torque_is_the_drives(quiet):
    """A controller answering each status at once (over ``memq://``, in the
    robot side's pump) is applied at the next tick: the answer to status k
    is the callback's torque of tick k+1; the drives then filter and
    rate-limit it against tau_J_d (the station's ArmDrives, libfranka's
    order) and the arm adds g(q); the success rate reaches 1."""
    lcm, side, statuses = side_of(quiet)
    answers = {}

    def answer(data):
        status = lcmt_panda_status.decode(data)
        k = status.robot_utime // 1000
        tau = np.zeros(7)
        tau[3] = 15.0 * math.cos(0.05 * k)  # joint 4, well within its 87 N m
        answers[status.utime] = tau
        lcm.Publish("PANDA_COMMAND", msg.encode_command(status.utime, tau))
    lcm.Subscribe("PANDA_STATUS", answer)
    station_context = lambda: side.station.GetMyContextFromRoot(side.context)  # noqa: E731
    applied = side.station.GetOutputPort("applied_torque")
    y = np.zeros(7)
    a = side.resolved.actuators
    assert a.low_pass_hz == 30.0 and np.all(a.torque_rate_limits == 1000.0)
    rate_limited = filtered = 0
    for k in range(150):
        side.step()
        u = side.loop.GetOutputPort("actuation").Eval(side.loop_context())
        if k == 0:
            np.testing.assert_array_equal(u, np.zeros(7))  # damping of the arm at rest
        else:
            np.testing.assert_array_equal(u, answers[statuses[k - 1].utime])  # tick k applies the answer to k-1
        # the drives' update at this tick (libfranka's lowpassFilter, then limitRate)
        z = y + A_30HZ * (u - y)
        step = np.clip(z, y - 1.0, y + 1.0)
        rate_limited += int(abs(step[3] - z[3]) > 1e-12)
        filtered += int(abs(step[3] - z[3]) <= 1e-12 and abs(step[3] - u[3]) > 1e-6)
        y = step
        np.testing.assert_allclose(applied.Eval(station_context()), y, rtol=0, atol=1e-12)
    assert rate_limited >= 5 and filtered >= 50  # both stages acted
    assert side.loop.success_rate(side.loop_context()) == 1.0
    assert side.counters()["answered_ticks"] == 149
    x = side.logs()["plant_state"]
    assert np.abs(x[:, 7 + 3]).max() > 0.05  # the torque reached the arm


def test_a_message_received_after_the_status_went_out_waits_for_the_next_tick(quiet):
    """The poll follows the publish at once (:619-622): what arrives after
    the status (on a loaded machine the robot process can be descheduled
    between the two, and a fast answer arrive before it polls) is the next
    tick's, so a command answering tick k's status is applied at k+1 at the
    earliest."""
    lcm, side, statuses = side_of(quiet)
    side.step()
    lcm.HandleSubscriptions(0)
    tau = np.full(7, 0.5)
    later = time.monotonic() + 3600.0  # stamped as arriving after any publish of this test
    side.inbox.push(msg.encode_command(statuses[0].utime, tau), arrival=later)
    side.step()
    assert side.counters()["received"] == 0 and len(side.inbox.pending()) == 1
    np.testing.assert_array_equal(side.loop.GetOutputPort("actuation").Eval(side.loop_context()), np.zeros(7))
    items, _ = side.inbox.drain(until=later)
    assert len(items) == 1 and side.inbox.pending() == []


def test_commands_that_include_gravity_hold_the_arm_with_remove_gravity_compensation(quiet):
    """With ``--remove_gravity_compensation`` a command of the whole torque
    ``g(q)`` holds the arm; sent without the flag it would lift it."""
    from drake_anc.station.robot_station import GravityTorque
    for remove, moves in ((True, False), (False, True)):
        lcm, side, statuses = side_of(quiet, remove_gravity_compensation=remove)
        gravity = GravityTorque(side.resolved.robot.make_plant(payload=True))
        lcm.Subscribe("PANDA_STATUS", lambda data: lcm.Publish("PANDA_COMMAND", msg.encode_command(
            struct.unpack_from(">q", data, 8)[0], gravity(lcmt_panda_status.decode(data).joint_position))))
        side.step(200)
        assert side.ended() is None or moves
        x = side.logs()["plant_state"]
        drift = np.abs(x[:, :7] - x[0, :7]).max()
        assert (drift > 1e-2) if moves else (drift < 1e-6), (remove, drift)


def test_on_the_arm_a_wrist_torque_ramped_beyond_its_limit_ends_control(quiet):
    """100 N m asked of joint 5 (12 N m): libfranka's rate limit ramps it by
    1 N m per tick; the tick it would pass 12 N m the Control stops the arm
    (a reflex, before any joint limit), the driver recovers, the report says
    so, and nothing more is published."""
    lcm, side, statuses = side_of(quiet)
    tau = np.zeros(7)
    tau[4] = 100.0
    lcm.Subscribe("PANDA_STATUS", lambda data: lcm.Publish("PANDA_COMMAND", msg.encode_command(
        struct.unpack_from(">q", data, 8)[0], tau)))
    ran = side.step(100)
    lcm.HandleSubscriptions(0)
    reason, joint, value = side.ended()
    assert (reason, joint) == ("torque_limit", 4) and value == pytest.approx(13.0)
    assert ran == 14 and len(statuses) == 14  # tick 0 damping, ticks 1-12 ramp the drive to 12 N m, tick 13 stops
    assert np.abs(side.logs()["applied_torque"][:, 4]).max() <= 12.0
    report = side.report()
    assert report["mode"] == "ended" and report["controller_lost"] is None
    assert report["control_ended"]["reflex"] and report["control_ended"]["robot_mode_after_recovery"] == "kIdle"
    assert "tau_j_range_violation" in report["control_ended"]["message"]
    assert side.step(5) == 0


# ================================================================ the app

def test_the_app_refuses_options_of_the_other_driver_and_arms_it_cannot_drive(capsys, tmp_path):
    url = f"udpm://239.255.76.67:{random.randint(20000, 30000)}?ttl=0"
    cases = [(["--driver", "franka", "--timeout", "0.1"], ["--timeout is an option of --driver drake_anc"]),
             (["--driver", "franka", "--no-wait"], ["--no-wait is an option of --driver drake_anc"]),
             (["--expire-sec", "0.2"], ["--expire-sec is an option of --driver franka"]),
             (["--driver", "franka", "--low-pass-freq", "600"], ["--low-pass-freq", "below 500 Hz"]),
             (["--driver", "franka", "--late-tick-probability", "1.5"], ["--late-tick-probability", "at most 1"]),
             (["--driver", "franka", "--channel-prefix", "X" * 46], ["--channel-prefix", "at most 45"]),
             (["--driver", "franka", "--lcm-url", url], ["drives 7 joints", "has 6"])]  # Section V's PUMA
    for argv, words in cases:
        code, out, err = run_here(capsys, "robot", *argv)
        assert code == EXIT_BAD_INPUT, (argv, err)
        assert_one_line(err, *words)
        assert out == ""


@pytest.mark.slow
def test_the_app_speaks_the_drivers_protocol_in_real_time_to_a_stand_in_controller(tmp_path):
    """``apps/robot.py --driver franka`` for 2 s, a stand-in controller in
    this process answering each status (zero torque: the arm holds itself)
    over UDP: statuses stamped with the wall clock and whole robot
    milliseconds, ground truth beside them, most ticks answered; counts
    with margins (the machine is shared)."""
    scenario = tmp_path / "panda_quiet.yaml"
    # A scenario of 1 s with a pose sensor, run for 2: the station is built
    # for the run's --duration (its sensor's tables were made for the
    # scenario's 1 s, and the arm stopped there with an internal error).
    scenario.write_text(PANDA_QUIET.replace("duration: 2.0", "duration: 1.0")
                        + "  sensor: {rate_hz: 120.0, latency: 0.008}\n")
    url = f"udpm://239.255.76.67:{random.randint(20000, 30000)}?ttl=0"
    lcm = DrakeLcm(url)
    statuses, truths = [], []

    def answer(data):
        utime, = struct.unpack_from(">q", data, 8)
        lcm.Publish("PANDA_COMMAND", msg.encode_command(utime, np.zeros(7)))
        statuses.append(lcmt_panda_status.decode(data))
    lcm.Subscribe("PANDA_STATUS", answer)
    lcm.Subscribe("PANDA_GROUND_TRUTH_POSE", lambda d: truths.append(lcmt_scope.decode(d)))
    start = time.time_ns() // 1000
    proc = subprocess.Popen(app_command("robot", "--driver", "franka", "--scenario", scenario, "--duration", "2",
                                        "--lcm-url", url), cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, stdin=subprocess.DEVNULL)
    deadline = time.monotonic() + 150
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            lcm.HandleSubscriptions(5)
    finally:
        if proc.poll() is None:
            proc.kill()
    out, err = proc.communicate(timeout=30)
    end = time.time_ns() // 1000
    assert proc.returncode == EXIT_OK, err
    report = json.loads(out)
    c = report["counters"]
    assert report["driver"] == "franka" and report["time"] == pytest.approx(2.0)
    assert report["control_ended"] is None and report["controller_lost"] is None
    assert c["command_ticks"] + c["damping_ticks"] == 2000  # the arm's own clock: every tick ran
    # This process's answers expire only when it stalls over 0.1 s (2 of 2000 measured in a loaded
    # full suite on two workers): a bound with margin, not none.
    assert c["expired"] < 200 and c["undecodable"] == 0
    # Over the run (measured 1096 and 432, loaded); the success rate is of the last 100
    # ticks only, when this process may lag (0.65 and 0.01 measured): a share, no bound.
    assert c["answered_ticks"] > 200 and 0.0 <= report["success_rate"] <= 1.0
    assert len(statuses) > 500  # UDP drops some when this process falls behind (measured 1487 of 2000)
    robot = np.array([s.robot_utime for s in statuses])
    wall = np.array([s.utime for s in statuses])
    assert np.all(robot % 1000 == 0) and np.all((robot >= 0) & (robot < 2_000_000))
    assert np.all(np.diff(np.sort(robot)) > 0)
    assert np.all(wall >= start + robot) and np.all(wall <= end)  # no tick before its time on the wall
    assert {s.robot_mode for s in statuses} == {lcmt_panda_status.kMove}
    assert len(truths) > 500 and all(t.size == 8 and t.value[7] % 1000 == 0 for t in truths)
    assert len({t.utime for t in truths} & set(wall.tolist())) > 0.5 * min(len(truths), len(wall))
    np.testing.assert_allclose([np.linalg.norm(t.value[3:7]) for t in truths], 1.0, atol=1e-9)



def test_a_real_time_side_is_warmed_up_on_a_scratch_copy_that_publishes_nothing(quiet, monkeypatch):
    """Before a real-time side's first tick a scratch copy of it (its own
    ``memq://``, not in real time) runs ``WARM_UP_TICKS`` ticks: nothing
    reaches the real side's LCM, and the real side starts at tick 0."""
    from drake_anc.hardware import robot_side
    built = []
    original = fd.build_franka_side

    def spy(scenario, lcm, config=None, **kwargs):
        side = original(scenario, lcm, config, **kwargs)
        built.append((lcm, kwargs.get("realtime", True), side))
        return side
    monkeypatch.setattr(fd, "build_franka_side", spy)
    lcm = DrakeLcm("memq://")
    heard = []
    lcm.Subscribe("PANDA_STATUS", heard.append)
    side = original(quiet, lcm, fd.FrankaDriverConfig(), realtime=True, telemetry=False)
    lcm.HandleSubscriptions(0)
    scratch_lcm, realtime, scratch = built[0]
    assert len(built) == 1 and not realtime and scratch_lcm is not lcm
    assert scratch.simulator.get_context().get_time() >= robot_side.WARM_UP_TICKS * fd.PERIOD - 1e-9
    assert heard == [] and side.simulator is None  # the real side: not started, nothing published
