"""The controller on drake-franka-driver's protocol
(``drake_anc.hardware.franka_controller``, ``apps/controller.py --driver
franka``) against its stated behaviour: first with injected messages and
clocks (the wall-clock stamps echoed, the robot's time base, missed
statuses counted and bridged, never a grid refusal, a robot at half the rate
refused, a silence ending it, the clock alignment with a skewed clock, the
rest command), the delay budget (the sampling rule at it, ``--delay-budget``),
then both sides in one process over ``memq://`` with a
stand-in motion capture on a skewed clock (the PC's jitter, isolated lost
statuses, the motion capture killed: prediction, rest, resume).  The apps:
``test_franka_controller_apps.py``."""

import copy
import logging
import random
import re
import time

import numpy as np
import pytest
from drake import lcmt_panda_command
from pydrake.lcm import DrakeLcm

from app_support import assert_one_line, run_here
from franka_support import InProcess, panda_mocap

from drake_anc.cli.common import EXIT_BAD_INPUT, EXIT_NO_PEER
from drake_anc.hardware import franka_driver as fd
from drake_anc.hardware.errors import SetupError
from drake_anc.hardware.controller_side import build_controller_diagram
from drake_anc.hardware.franka_controller import (REST_H_LAMBDA, FrankaControllerConfig, FrankaControllerNode,
                                                  RestCommand, RobotClock, decode_franka_status,
                                                  franka_controller_scenario, with_command_delay)
from drake_anc.hardware.mocap import ClockAlignment
from drake_anc.hardware.messages import encode_pose
from drake_anc.hardware.start_checks import transform_to_pose
from drake_anc.resolution import resolve
from drake_anc.resolution.sampling import delay_step_scale, weight_loop_limit
from drake_anc.scenario import load_scenario

H = fd.PERIOD
EPOCH = 1_700_000_000_000_000
MOCAP_EPOCH = 9_000_000.0  # s: the motion capture's clock, unrelated to the others


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(data=panda_mocap(3.0))


class Injected:
    """A :class:`FrankaControllerNode` on ``memq://``, its clock the test's
    ``now``; statuses and samples injected with their arrival times; the
    commands it publishes collected."""

    def __init__(self, scenario, clock=None, **config):
        self.lcm = DrakeLcm("memq://")
        self.now = 100.0
        self.node = FrankaControllerNode(scenario, self.lcm, FrankaControllerConfig(**config),
                                         clock=clock or (lambda: self.now))
        self.commands = []
        self.lcm.Subscribe("PANDA_COMMAND", lambda d: self.commands.append(lcmt_panda_command.decode(d)))
        robot = self.node.robot
        self.q0 = robot.initial_positions.copy()
        self.pose0 = transform_to_pose(robot.start_pose())

    def status(self, k, utime, arrival=None, q=None):
        z = np.zeros(7)
        data = fd.encode_franka_status(utime, self.q0 if q is None else q, z, self.q0, z, z, z, 1.0, fd.ROBOT_MODE_MOVE,
                                       int(k) * 1000)
        self.node.pairing.receive_status(data, arrival)
        self.lcm.HandleSubscriptions(0)

    def sample(self, stamp_us, arrival=None, pose=None):
        self.node.pairing.receive_pose(encode_pose(int(stamp_us), self.pose0 if pose is None else pose), arrival)


# ================================================================ injected messages

def test_wall_clock_stamps_are_echoed_time_is_the_robots_and_no_grid_is_asked(scenario):
    """Statuses stamped with a jittering wall clock (never on a grid) and
    whole robot milliseconds: each command echoes its status's utime, the
    controller's time is ``(k - k0) h`` from robot_utime, isolated gaps are
    missed samples (counted, bridged, never a refusal), a repeat gets the
    same command again, an older status is dropped; the pose is the newest
    sample by its stamp, its capture carried onto the robot's clock."""
    rig = Injected(scenario)
    rng = np.random.default_rng(3)
    base = 100.0  # the controller's clock at robot time 0
    latency = scenario.robot.sensor.latency
    sent, j = {}, 0
    skipped = {60, 75, 140}
    for k in range(9, 200):
        r = k * H
        while base + j / 120.0 + latency + 40e-6 <= base + r:  # the samples (120 Hz, 8 ms late) come as they do
            rig.sample((MOCAP_EPOCH + j / 120.0) * 1e6, arrival=base + j / 120.0 + latency + 40e-6)
            j += 1
        if k in skipped:
            continue
        utime = EPOCH + k * 1000 + int(rng.integers(0, 900))  # the PC's jitter on the wall clock
        sent[k] = utime
        rig.status(k, utime, arrival=base + r + 25e-6)
    node = rig.node
    assert node.refused is None and node.failed is None
    assert node.k_origin == 9 and node.counts["status_before_pose"] == 0
    assert [c.utime for c in rig.commands] == [sent[k] for k in sorted(sent)]  # echoed, one per status
    assert all(c.num_joint_position == 0 and c.num_joint_velocity == 0 and c.num_joint_torque == 7
               and c.control_mode_expected == fd.CONTROL_MODE_TORQUE for c in rig.commands)
    assert node.counts["missed_status"] == len(skipped) and node.counts["updates"] == len(sent)
    assert node.step.context.get_time() == pytest.approx((200 - 9) * H, abs=1e-12)  # the next sample's, prefetched
    predictor = node.step.diagram.GetSubsystemByName("torque_controller").GetSubsystemByName("pose_predictor")
    history = predictor.GetMyContextFromRoot(node.step.context).get_discrete_state(0).get_value()
    assert history[0] == pytest.approx((199 - 9) * H, abs=1e-12)  # updated at every sample, the missed ones too
    # The newest sample's capture time on the robot's clock (the two arrival floors 40 and 25 us apart).
    j -= 1
    assert node.pairing.newest[0] == int((MOCAP_EPOCH + j / 120.0) * 1e6)
    assert node.pairing.capture_time(node.pairing.newest[0]) == pytest.approx(j / 120.0, abs=20e-6)
    # A repeat, then an older one.
    before = len(rig.commands)
    rig.status(199, sent[199] + 5, arrival=base + 0.2)
    rig.status(150, sent[150], arrival=base + 0.2)
    assert node.counts["duplicate_status"] == 1 and node.counts["out_of_order_status"] == 1
    assert len(rig.commands) == before + 1 and rig.commands[-1].utime == sent[199]


def _feed(rig, ks, latency, j=0):
    """Statuses ``ks`` (on the robot's clock, a jittering wall clock) with
    the 120 Hz samples that came before each; returns the sample count."""
    base = 100.0
    for k in ks:
        r = k * H
        while j / 120.0 + latency + 40e-6 <= r:
            rig.sample((MOCAP_EPOCH + j / 120.0) * 1e6, arrival=base + j / 120.0 + latency + 40e-6)
            j += 1
        rig.status(k, EPOCH + k * 1000 + (k * 37) % 900, arrival=base + r + 25e-6,
                   q=rig.q0 + 1e-3 * np.sin(np.arange(7) + k * H))
    return j


def _diagram_states(node):
    ctx = node.step.context
    return np.concatenate([ctx.get_discrete_state(i).get_value() for i in range(ctx.num_discrete_state_groups())])


def test_after_missed_statuses_the_answer_goes_first_and_at_most_three_are_bridged(scenario, monkeypatch):
    """After a gap the answer is computed from the states as the last answer
    left them (the held updates of the missed samples run after it is sent:
    a controller that bridges none sends the same torque, bit for bit); of
    five missed samples the newest three are bridged, two skipped (counted),
    and the next answer carries what the bridged updates did."""
    from drake_anc.hardware import franka_controller as fc
    latency = scenario.robot.sensor.latency
    bridging, none = Injected(scenario), Injected(scenario)
    monkeypatch.setattr(fc, "MAX_BRIDGED", 3)
    j = _feed(bridging, range(9, 41), latency)
    _feed(bridging, [46], latency, j)
    monkeypatch.setattr(fc, "MAX_BRIDGED", 0)
    j = _feed(none, range(9, 41), latency)
    _feed(none, [46], latency, j)
    assert fc.MAX_BRIDGED == 0 and none.node.counts["skipped_samples"] == 5
    node = bridging.node
    assert node.counts["missed_status"] == 5 and node.counts["skipped_samples"] == 2
    assert node.counts["updates"] == none.node.counts["updates"] == 33
    np.testing.assert_array_equal(bridging.commands[-1].joint_torque, none.commands[-1].joint_torque)
    history = node.step.diagram.GetSubsystemByName("torque_controller").GetSubsystemByName("pose_predictor")
    newest = history.GetMyContextFromRoot(node.step.context).get_discrete_state(0).get_value()[0]
    assert newest == pytest.approx((46 - 9) * H, abs=1e-12)  # the bridged updates before the answered one's
    assert not np.array_equal(_diagram_states(node), _diagram_states(none.node))  # the bridged updates ran
    monkeypatch.setattr(fc, "MAX_BRIDGED", 3)
    _feed(bridging, [47], latency, j)
    _feed(none, [47], latency, j)
    assert np.abs(np.subtract(bridging.commands[-1].joint_torque, none.commands[-1].joint_torque)).max() > 0.0


def test_statuses_before_a_fresh_pose_wait_and_a_robot_at_half_the_rate_is_refused(scenario):
    """No pose yet, or only a stale one: statuses are not answered (the
    driver damps meanwhile); then a robot at 500 Hz (robot_utime every 2 ms)
    is refused after five updates, by StatusSpacing on robot_utime."""
    rig = Injected(scenario)
    rig.status(0, EPOCH, arrival=100.0)
    rig.sample(MOCAP_EPOCH * 1e6, arrival=100.0 + 0.008)
    rig.status(40, EPOCH + 40_000, arrival=100.04)  # the sample is 40 ms old: not fresh
    assert rig.commands == [] and rig.node.counts["status_before_pose"] == 2
    for k in range(0, 12, 2):
        rig.sample((MOCAP_EPOCH + 0.042 + k * H) * 1e6, arrival=100.042 + k * H + 0.008)
        rig.status(42 + k, EPOCH + (42 + k) * 1000 + 7, arrival=100.042 + k * H + 0.009)
    assert rig.node.refused is not None and "every 2 periods" in rig.node.refused and "500 Hz" in rig.node.refused
    assert len(rig.commands) == 5


def test_a_motion_capture_streaming_before_the_driver_does_not_rest_the_arm(scenario):
    """Samples for a second before the first status (a real motion capture
    runs while the controller waits for the driver: 120 of them, more than
    the 64 kept for the alignment), then statuses and samples together: the
    silence is measured from the newest sample's arrival, so no rest; and
    the newest sample's capture is never later than its arrival less the
    latency.  (A silence of the newest sample's arrival taken only from the
    first 64 early samples read as infinite: a rest at the second update.)"""
    rig = Injected(scenario)
    latency = scenario.robot.sensor.latency
    for j in range(120):
        rig.sample((MOCAP_EPOCH + j / 120.0) * 1e6, arrival=100.0 + j / 120.0 + latency)
    j = 120
    for k in range(1000, 1100):
        r = (k - 1000) * H
        while j / 120.0 + latency <= 1.0 + r:
            rig.sample((MOCAP_EPOCH + j / 120.0) * 1e6, arrival=100.0 + j / 120.0 + latency)
            j += 1
        rig.status(k, EPOCH + k * 1000, arrival=101.0 + r)
    node = rig.node
    assert node.refused is None and node.failed is None
    assert node.counts["updates"] == 100 and node.counts["rests"] == 0 and node.counts["rest_updates"] == 0
    assert node.pairing.silence(1.099) < 1.5 / 120.0
    newest = node.pairing.newest[0]
    assert node.pairing.capture_time(newest) <= node.pairing.robot_clock.now(node.pairing.newest_arrival) - latency


def test_a_silence_ends_the_controller(scenario):
    """The driver says nothing when its loop ends: no status for
    ``idle_exit`` after the last one ends the controller (robot_lost, the
    app's exit 6), its line saying that control is over."""
    rig = Injected(scenario, clock=time.monotonic)
    rig.sample(MOCAP_EPOCH * 1e6)
    for k in range(3):
        rig.status(k, EPOCH + k * 1000)
    report = rig.node.spin(idle_exit=0.3)
    silent = time.monotonic() - rig.node.last_receive  # since the last status arrived
    assert 0.3 <= silent < 5.0
    assert report["robot_lost"].startswith("no status for 0.3 s after the one of t = 0.002 s, and control is over")
    assert report["counts"]["updates"] == 3


def test_a_checkpoint_is_on_the_robots_clock_and_resumed_from(scenario, tmp_path):
    """The checkpoint's time is robot_utime (the wall clock is not the
    arm's): a restarted controller resumes on a later status with the same
    task time origin and states; a robot whose clock is behind the
    checkpoint (it restarted) is refused."""
    path = tmp_path / "franka.ckpt"
    rig = Injected(scenario, checkpoint=str(path), checkpoint_every=0)
    start = rig.pose0 + np.r_[0.004, -0.003, 0.002, 0, 0, 0, 0]  # the path begins at the measured pose
    rig.sample(MOCAP_EPOCH * 1e6, arrival=100.008, pose=start)
    for k in range(8, 30):
        rig.status(k, EPOCH + k * 1000 + 333, arrival=100.0 + k * H)
    np.testing.assert_allclose(rig.node.step.trajectory_states()[0], start)
    reference = rig.node.step.reference_position().copy()
    rig.node.finish()
    saved = np.load(path)
    assert int(saved["utime"]) == 29_000 and int(saved["wall_utime"]) == EPOCH + 29_333 and int(saved["k_origin"]) == 8
    phi = rig.node.adaptive_states()["phi_hat"]
    again = Injected(scenario, checkpoint=str(path))
    np.testing.assert_array_equal(again.node.adaptive_states()["phi_hat"], phi)
    again.sample((MOCAP_EPOCH + 0.040) * 1e6, arrival=100.048)  # elsewhere: the path keeps its start
    again.status(40, EPOCH + 40_000, arrival=100.041)
    assert again.node.refused is None and again.node.k_origin == 8 and len(again.commands) == 1
    assert again.node.step.context.get_time() == pytest.approx(33 * H)  # the next sample's (prefetched)
    np.testing.assert_allclose(again.node.step.trajectory_states()[0], start)
    assert np.linalg.norm(again.node.step.reference_position() - reference) < 1e-3  # 4 ms further on the path
    late = Injected(scenario, checkpoint=str(path))
    late.sample(MOCAP_EPOCH * 1e6, arrival=100.008)
    late.status(20, EPOCH + 20_000, arrival=100.02)
    assert "the robot restarted" in late.node.refused and late.commands == []


def test_the_clock_alignment_of_a_skewed_clock():
    """Stamps of a clock 150 ppm fast and 10^9 s off, delays of 0.8 ms plus
    an exponential tail and rare 20 ms stalls: after 2 s the map's error is
    below 50 us and the skew is found within 30 ppm; its inverse is exact; a
    jump (the sender restarted) starts it afresh."""
    rng = np.random.default_rng(7)
    a = ClockAlignment()
    errors, skew = [], 150e-6
    for i in range(6000):
        c = i * 1e-3 + rng.uniform(0, 2e-4)
        stamp = int(round(((1 + skew) * c + 1e9) * 1e6))
        delay = 0.8e-3 + rng.exponential(3e-4) + (0.02 if rng.random() < 0.01 else 0.0)
        a.update(stamp, 50.0 + c + delay)
        if c > 2.0:
            errors.append(a.to_receiver_time(stamp) - (50.0 + c + 0.8e-3))
    assert np.max(np.abs(errors)) < 50e-6 and abs(a.skew_ppm - 150) < 30
    assert a.to_stamp_us(a.to_receiver_time(stamp)) == pytest.approx(stamp, abs=1e-3)
    assert a.resets == 0
    a.update(stamp + 10_000_000, 50.0 + 6.0)
    assert a.resets == 1 and a.to_receiver_time(stamp + 10_000_000) == pytest.approx(56.0)


def test_the_robot_clock_is_the_least_delayed_recent_status_carried_forward():
    """:class:`RobotClock` against its definition, ``a + max(r_i - a_i)``
    over the statuses that arrived in the last 0.1 s (at least the newest),
    on a robot whose clock runs 5 % slow with stalls and bursts."""
    rng = np.random.default_rng(3)
    clock, seen = RobotClock(window=0.1), []
    a = 100.0
    for i in range(3000):
        a += rng.exponential(1e-3) + (0.15 if rng.random() < 0.002 else 0.0)
        r = 0.95 * i * 1e-3
        clock.update(r, a)
        seen.append((a, r - a))
        at = a + rng.uniform(0, 2e-3)
        window = [d for arrival, d in seen if arrival >= a - 0.1]  # the newest among them
        assert clock.now(at) == pytest.approx(at + max(window), abs=1e-12)


def test_the_rest_command_is_within_the_drives_limits_and_stable_behind_the_driver(scenario):
    """``-kd v - kp (q - q_hold)`` clipped at the limiter's limits and
    rate-limited from the last command; kd the driver's gains scaled to
    ``h lambda_max(M^-1 kd) = 0.2``; every eigen-mode of it, with the
    protocol's tick of delay, the drive's 30 Hz filter and the plant's step
    (a direct 4x4 eigenvalue problem per mode), is stable."""
    rig = Injected(scenario)
    node = rig.node
    rest = RestCommand(node.robot, node.limit, node.max_step, H)
    q = node.robot.initial_positions
    previous = np.array([20.0, -30.0, 5.0, 0.0, 11.0, -3.0, 1.0])
    rest.start(q, previous)
    M = node.robot.mass_matrix(q)
    lam = np.linalg.eigvals(np.linalg.solve(M, np.diag(rest.kd))).real
    assert H * lam.max() == pytest.approx(REST_H_LAMBDA, rel=1e-9) and np.all(rest.kd <= fd.KD + 1e-12)
    v = np.array([0.5, -0.5, 0.2, 1.0, -2.0, 2.0, 3.0])
    taus = [previous]
    for _ in range(40):
        taus.append(rest.command(q + 0.01, v))
    taus = np.array(taus)
    assert np.all(np.abs(np.diff(taus, axis=0)) <= node.max_step + 1e-12)
    assert np.all(np.abs(taus[1:]) <= node.limit + 1e-12)
    np.testing.assert_allclose(taus[-1], np.clip(-rest.kd * v - rest.kp * 0.01, -node.limit, node.limit))
    a = fd.low_pass_gain(30.0, H)
    for ld in lam:  # per mode: [x; v; y; u], x+ = x + h v+, v+ = v + h y, y+ = y + a (u - y), u+ = -kd v - kp x
        lp = ld / rest.hold_time
        A = np.array([[1, H, H * H, 0], [0, 1, H, 0], [0, 0, 1 - a, a], [-lp, -ld, 0, 0]])
        assert np.max(np.abs(np.linalg.eigvals(A))) < 1.0


def test_the_re_latched_reference_passes_through_the_pose_then_returns_to_the_path(scenario):
    """``RelatchedReference``: the path itself before a re-latch; at the
    re-latch the pose (position and orientation); a consistent reference
    while it returns (``pd_dot``, ``pd_ddot`` the derivatives of ``pd``,
    ``wd`` and ``wd_dot`` those of ``qd``: finite differences); the path
    again from ``blend_time`` on."""
    from pydrake.systems.framework import DiagramBuilder
    from drake_anc.controller.trajectory import trajectory_from_config
    from drake_anc.core.layout import PD, PD_DDOT, PD_DOT, QD, WD, WD_DOT
    from drake_anc.hardware.relatch import RelatchedReference
    from drake_anc.resolution import resolve
    resolved = resolve(scenario, warn=False)
    builder = DiagramBuilder()
    path = builder.AddSystem(trajectory_from_config(scenario.trajectory, start_pose=resolved.X_WE_start))
    moved = builder.AddSystem(RelatchedReference(blend_time=1.5))
    builder.Connect(path.GetOutputPort("reference"), moved.GetInputPort("path_reference"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    sub = moved.GetMyMutableContextFromRoot(context)

    def at(t):
        context.SetTime(t)
        return moved.GetOutputPort("reference").Eval(sub).copy(), path.GetOutputPort("reference").Eval(
            path.GetMyContextFromRoot(context)).copy()

    out, raw = at(0.7)
    np.testing.assert_array_equal(out, raw)
    pose = np.concatenate([raw[PD] + [0.02, -0.01, 0.005], [np.cos(0.2), np.sin(0.2), 0.0, 0.0]])
    moved.relatch(sub, pose)
    out, _ = at(0.7)
    np.testing.assert_allclose(out[PD], pose[:3], atol=1e-15)
    np.testing.assert_allclose(out[QD], pose[3:], atol=1e-12)
    e = 1e-5
    for t in (0.9, 1.45, 2.0):
        (a, _), (b, _), (c, _) = at(t - e), at(t), at(t + e)
        np.testing.assert_allclose((c[PD] - a[PD]) / (2 * e), b[PD_DOT], atol=1e-7)
        np.testing.assert_allclose((c[PD_DOT] - a[PD_DOT]) / (2 * e), b[PD_DDOT], atol=1e-5)
        q_dot = (c[QD] - a[QD]) / (2 * e)  # w = 2 q_dot q^* (world frame)
        qc = np.array([b[QD][0], -b[QD][1], -b[QD][2], -b[QD][3]])
        from drake_anc.controller.trajectory import quaternion_product
        np.testing.assert_allclose(2 * quaternion_product(q_dot, qc)[1:], b[WD], atol=1e-7)
        np.testing.assert_allclose((c[WD] - a[WD]) / (2 * e), b[WD_DOT], atol=1e-5)
    out, raw = at(0.7 + 1.5)
    np.testing.assert_array_equal(out, raw)


def test_the_status_decoder_is_the_generated_one_and_strict():
    q, v = np.arange(7.0), -np.arange(7.0)
    data = fd.encode_franka_status(EPOCH + 3, q, v, q, q, v, q, 0.25, fd.ROBOT_MODE_MOVE, 17_000)
    s = decode_franka_status(data)
    assert (s.utime, s.robot_utime, s.success_rate, s.robot_mode) == (EPOCH + 3, 17_000, 0.25, fd.ROBOT_MODE_MOVE)
    np.testing.assert_array_equal(s.joint_state, np.concatenate([q, v]))
    np.testing.assert_array_equal(s.torque_commanded, v)
    from drake_anc.hardware.messages import MessageError
    for bad in (data[:-1], data + b"\0", b"x" * len(data),
                fd.encode_franka_status(1, q + np.nan, v, q, q, v, q, 0.0, 2, 0)):
        with pytest.raises(MessageError):
            decode_franka_status(bad)


# ================================================================ the delay budget

def test_the_delay_budget_is_a_whole_number_of_ticks_from_one():
    """``FrankaControllerConfig.delay_budget``: the protocol's own tick by
    default; less than a tick, or not a whole number of them, refused."""
    assert FrankaControllerConfig().delay_budget == 1 and FrankaControllerConfig(delay_budget=3).delay_budget == 3
    for bad in (0, -1, 1.5, "2", True, None):
        with pytest.raises(SetupError, match="delay_budget: a whole number of ticks >= 1"):
            FrankaControllerConfig(delay_budget=bad)


@pytest.fixture(scope="module")
def panda_lab():
    """scenarios/panda_lab.yaml as the controller runs it on the Franka, resolved."""
    s, _ = franka_controller_scenario(load_scenario("panda_lab"))
    return resolve(s, warn=False)


def weight_warnings(caplog):
    return [r.getMessage() for r in caplog.records if "law (26)'s fixed-rate step" in r.getMessage()]


def test_the_sampling_rule_at_the_budget_caps_k1_along_the_path(panda_lab, caplog):
    """panda_lab (K1 alone, ``h lambda_max`` 0.240 at the start, 0.596 at
    15.71 s along its path: the shoulder through ``theta_2 = 0``): at the
    protocol's tick the held loop is stable below 0.520 and law (26)'s step
    below 0.272, and K1's modes are capped at 0.8 of the latter (0.218) at
    every sample, so the step runs unscaled and unwarned; at 3 ticks the cap
    follows the step's limit there (0.8 x 0.109) and the step is scaled for
    the start pose's uncapped mode as before the cap (by about 0.17, said)."""
    with caplog.at_level(logging.WARNING, logger="drake_anc.hardware.controller"):
        one = with_command_delay(panda_lab).sampling
    assert one == with_command_delay(panda_lab, 1).sampling and one.command_delay == 1
    assert one.h_lambda == pytest.approx(0.240, abs=1e-3) and one.stable_limit == pytest.approx(0.5198, abs=1e-4)
    assert one.path_h_lambda == pytest.approx(0.596, abs=2e-3) and one.path_time == pytest.approx(15.71, abs=0.05)
    limit = weight_loop_limit(one.lag, 1)
    assert limit == pytest.approx(0.2724, abs=1e-3) and one.stiffness_cap == pytest.approx(0.8 * limit, rel=1e-12)
    assert one.worst_h_lambda == one.stiffness_cap and one.stable and delay_step_scale(one) == 1.0
    assert weight_warnings(caplog) == []
    (said,) = [r.getMessage() for r in caplog.records if "K1's modes capped" in r.getMessage()][:1]
    assert "at h * lambda = 0.218 at every sample for the protocol's tick" in said
    assert "1 of 7 at the start (the stiffest 0.24), 1 at the path's stiffest point (t = 15.71 s, 0.596)" in said
    assert "0.596 at most along the path (t = 15.71 s)" in one.message()
    assert "K1's modes capped at h * lambda = 0.218 at every sample" in one.message()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="drake_anc.hardware.controller"):
        three = with_command_delay(panda_lab, 3)
    report = three.sampling
    assert report.command_delay == 3 and report.stable and report.stable_limit == pytest.approx(0.2731, abs=1e-4)
    assert report.stiffness_cap == pytest.approx(0.8 * weight_loop_limit(report.lag, 3), rel=1e-12)
    assert report.stiffness_cap == pytest.approx(0.0875, abs=1e-3)
    assert delay_step_scale(report) == pytest.approx(0.170, abs=2e-3)
    (line,) = weight_warnings(caplog)
    assert "step scaled by 0.17" in line and "a delay budget of 3 ticks" in line
    weights = build_controller_diagram(three).GetSubsystemByName("weight_adaptation")
    unscaled = build_controller_diagram(with_command_delay(panda_lab)).GetSubsystemByName("weight_adaptation")
    assert weights.lag_factor == pytest.approx(delay_step_scale(report) * unscaled.lag_factor, rel=1e-12)
    terms = build_controller_diagram(three).GetSubsystemByName("torque_controller").GetSubsystemByName("terms")
    assert terms.slope_schedule.stiffness_target == report.stiffness_cap


def test_a_cap_that_reaches_the_heavy_modes_is_refused_and_names_the_factor_on_k1(panda_lab):
    """At 4 ticks the cap (0.8 x 0.0725) would soften 4 of the Panda's 7
    modes at the start pose (0.240, 0.157, 0.133, 0.085), more than the
    light half: refused, the line naming the factor on K1 that leaves three
    above it; K1 scaled by it runs at 4 ticks."""
    with pytest.raises(SetupError) as refused:
        with_command_delay(panda_lab, 4)
    line = str(refused.value)
    assert "K1's modes are capped at h * lambda = 0.058 at every sample, which softens 4 of its 7 modes" in line
    factor = float(re.search(r"scale controller.K1 by ([0-9.]+) or less", line).group(1))
    assert factor == pytest.approx(0.058 / 0.0854, abs=0.01)
    changed = copy.deepcopy(panda_lab.scenario)
    changed.controller.K1 = [factor * k for k in changed.controller.K1]
    assert with_command_delay(resolve(changed, warn=False), 4).sampling.stiffness_cap == pytest.approx(0.058, abs=1e-3)


def test_the_sampling_rule_at_the_budget_refuses_where_no_step_is_stable_and_names_the_factor_on_k1(panda_lab):
    """At 8 ticks law (26)'s step has no stable mode (its slow modes unstable
    on their own): no cap, and the held loop along the path (0.596 against
    0.132) is refused, the line saying both numbers and the factor on K1;
    K1 scaled by it passes the held loop's check, by a little more (1 %) not."""
    with pytest.raises(SetupError) as refused:
        with_command_delay(panda_lab, 8)
    line = str(refused.value)
    assert "unstable with a delay budget of 8 ticks (h * lambda_max = 0.596 >= 0.132, the limit at 8 ticks)" in line
    assert "0.596 at most along the path" in line
    factor = float(re.search(r"scale controller.K1 by ([0-9.]+) or less", line).group(1))
    assert factor == pytest.approx(0.132 / 0.596, abs=0.003)

    def scaled(f):
        changed = copy.deepcopy(panda_lab.scenario)
        changed.controller.K1 = [f * k for k in changed.controller.K1]
        return resolve(changed, warn=False)

    assert with_command_delay(scaled(factor), 8).sampling.stable
    with pytest.raises(SetupError, match="unstable with a delay budget of 8 ticks"):
        with_command_delay(scaled(factor * 1.01), 8)


def test_the_app_refuses_a_bad_delay_budget_and_runs_at_a_good_one(panda_lab, capsys, caplog):
    """``apps/controller.py --delay-budget``: exit 2 and one line for 0, -1,
    'x' and on the other driver; on panda_lab 8 ticks refused before
    anything runs (the same line), 3 started with K1's modes capped and the
    network's step scaled, both said (here waiting for a driver that never
    comes: exit 5).  (The
    ``panda_lab`` fixture has the Panda's file parsed already: Drake's parser
    notes once per process what it ignores, a warning line of its own.)"""
    url = f"udpm://239.255.76.67:{random.randint(20000, 30000)}?ttl=0"
    cases = [(["--delay-budget", "2"], ["--delay-budget is an option of --driver franka"]),
             (["--driver", "franka", "--delay-budget", "0"], ["--delay-budget", "must be >= 1"]),
             (["--driver", "franka", "--delay-budget", "-1"], ["--delay-budget", "must be >= 1"]),
             (["--driver", "franka", "--delay-budget", "x"], ["--delay-budget", "a whole number of ticks"]),
             (["--driver", "franka", "--delay-budget", "8", "--scenario", "panda_lab", "--lcm-url", url],
              ["unstable with a delay budget of 8 ticks", "0.596 >= 0.132", "scale controller.K1 by 0.22"])]
    for argv, words in cases:
        code, out, err = run_here(capsys, "controller", *argv)
        assert code == EXIT_BAD_INPUT, (argv, err)
        assert_one_line(err, *words)
    with caplog.at_level(logging.WARNING, logger="drake_anc.hardware.controller"):
        code, out, err = run_here(capsys, "controller", "--driver", "franka", "--delay-budget", "3", "--scenario",
                                  "panda_lab", "--lcm-url", url, "--start-timeout", "0.1")
    assert code == EXIT_NO_PEER, err
    assert "the sampling rule with 3 ticks between a status and the tick its answer acts at" in out
    (line,) = weight_warnings(caplog)
    assert "step scaled by 0.17 for a delay budget of 3 ticks" in line
    assert any("K1's modes capped at h * lambda = 0.0875 at every sample" in r.getMessage() for r in caplog.records)


# ================================================================ both sides in one process

LOSS = (1.0, 1.4)  # s of robot time with the motion capture off
SKEW_PPM = 1000.0
DROPPED = lambda k: k > 100 and k % 97 == 0  # noqa: E731 - isolated lost statuses


@pytest.fixture(scope="module")
def loop(scenario):
    """2.1 s of the Panda over ``memq://``: the driver's PC jitter on, a
    status in 97 lost, the motion capture 1000 ppm fast and killed from 1.0
    to 1.4 s; a record of every update."""
    rig = InProcess(scenario, skew_ppm=SKEW_PPM, drop=DROPPED)
    rig.mocap.off(*LOSS)
    node = rig.node
    rows = []
    original = node.pairing.on_status

    def spy(status, t_rx):
        before = node.counts["updates"]
        original(status, t_rx)
        if node.counts["updates"] > before:
            d, ctx = node.step.diagram, node.step.context
            est = d.GetSubsystemByName("estimator")
            moved = d.GetSubsystemByName("relatched_reference")
            rows.append(dict(k=status.robot_utime // 1000, utime=status.utime, resting=node.resting,
                             tau=node.last_tau.copy(), v=status.velocity.copy(),
                             phi=est.GetOutputPort("phi_hat").Eval(est.GetMyContextFromRoot(ctx)).copy(),
                             offset=moved.offset(moved.GetMyContextFromRoot(ctx)),
                             reference=node.step.reference_position().copy()))
    node.pairing.on_status = spy
    rig.run(2100)
    return rig, rows


def test_in_process_the_loop_runs_on_robot_time_through_the_jitter_and_lost_statuses(loop):
    """Every status that reaches the controller is answered (its wall-clock
    utime echoed: none expires), the driver applies the answer at the next
    tick, the lost ones are counted as missed samples, and the arm follows
    the path without a reflex."""
    rig, rows = loop
    node, side = rig.node, rig.side
    c = side.counters()
    assert side.ended() is None and side.diverged is None
    assert c["expired"] == 0 and c["command_ticks"] + c["damping_ticks"] == 2100
    start, last = rows[0]["k"], 2099 - 1  # the last tick's status is never delivered (no tick after it)
    lost = sum(DROPPED(k) for k in range(start, last + 1))
    assert rig.dropped == sum(DROPPED(k) for k in range(last + 1)) and lost >= 15
    assert node.counts["missed_status"] == lost and node.refused is None
    assert node.counts["updates"] == last + 1 - start - lost and rows[-1]["k"] == last
    assert c["answered_ticks"] >= node.counts["updates"] - 2  # each answer applied the tick after its status
    jitter = np.diff([r["utime"] for r in rows]) - 1000 * np.diff([r["k"] for r in rows])
    assert np.abs(jitter).max() > 50  # the wall clock jittered; robot time did not
    t, p = rig.tool_positions()
    reference = {r["k"]: r["reference"] for r in rows}
    err = [np.linalg.norm(p[i] - reference[int(round(ti / H))]) for i, ti in enumerate(t)
           if int(round(ti / H)) in reference and 0.5 <= ti < LOSS[0]]
    assert max(err) < 0.05  # the start transient of a 30 % kinematic error (in the diagram: 71 mm peak)
    v = side.logs()["plant_state"][:, 7:]
    assert np.abs(v).max() < 2.0  # under the Panda's velocity limits (2.175, 2.61 rad/s)


def test_in_process_the_motion_capture_is_aligned_across_its_skewed_clock(loop):
    """Each sample's capture time carried onto the robot's clock: within
    1.2 ms (the samples land on 1 ms robot ticks) after 0.5 s, though the
    clock runs 1 ms/s fast; the skew is found."""
    rig, _ = loop
    pairing = rig.node.pairing
    errors = []
    for stamp, r_true in rig.mocap.published:
        r_capture = (stamp * 1e-6 - rig.mocap.offset) / rig.mocap.speed
        if r_capture > 0.5:
            errors.append(pairing.capture_time(stamp) - r_capture)
    assert len(errors) > 100 and np.max(np.abs(errors)) < 1.2e-3
    assert abs(pairing.mocap_clock.skew_ppm - SKEW_PPM) < 300


def test_in_process_killing_the_motion_capture_rests_the_arm_then_control_resumes(loop):
    """The motion capture off from 1.0 s: the controller predicts from the
    encoders for 0.2 s beyond the sensor's latency, then sends the rest
    command (within the drives' limits and rate, the arm brought to rest,
    the adaptive laws held); the first fresh sample after 1.4 s resumes it,
    the path re-latched through the predicted pose; no reflex."""
    rig, rows = loop
    node = rig.node
    assert node.counts["rests"] == 1 and node.counts["resumes"] == 1 and not node.resting
    resting = [r for r in rows if r["resting"]]
    last_sample = max(r for _, r in rig.mocap.published if r < LOSS[0])  # robot time of the last capture before
    t_rest = (resting[0]["k"]) * H
    assert t_rest == pytest.approx(last_sample + 0.008 + 0.2, abs=0.004)
    t_back = (resting[-1]["k"] + 1) * H
    first_back = min(r for _, r in rig.mocap.published if r >= LOSS[0])
    assert first_back + 0.008 <= t_back <= first_back + 0.008 + 0.004
    assert node.counts["rest_updates"] == len(resting)
    taus = np.array([r["tau"] for r in rows])
    i0 = rows.index(resting[0])
    assert np.all(np.abs(np.diff(taus[i0 - 1:i0 + len(resting) + 1], axis=0)) <= node.max_step + 1e-9)
    assert np.all(np.abs(taus) <= node.limit + 1e-9)
    assert np.abs(resting[-1]["v"]).max() < 0.05  # at rest before the resume
    assert np.abs(resting[0]["v"]).max() > 4 * np.abs(resting[-1]["v"]).max()
    np.testing.assert_array_equal(resting[0]["phi"], resting[-1]["phi"])  # law (25) held
    before, after = rows[i0 + len(resting) - 1], rows[i0 + len(resting)]
    assert np.any(before["offset"] != after["offset"]) and np.all(before["offset"] == rows[0]["offset"])
    assert after["offset"][7] == pytest.approx((after["k"] - rows[0]["k"]) * H)  # latched at the resume
    assert rig.side.ended() is None
    t, p = rig.tool_positions()
    reference = {r["k"]: r["reference"] for r in rows}
    err = [np.linalg.norm(p[i] - reference[int(round(ti / H))]) for i, ti in enumerate(t)
           if int(round(ti / H)) in reference and ti > t_back]
    assert err[0] < 0.002 and max(err) < 0.02  # re-latched at the arm's pose, then tracking from rest
